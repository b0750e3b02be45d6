# How well the AGVs carry the platform where it was commanded: the realised pose (forward
# kinematics of the three AGV odometries) against the commanded pose at the same time.

std_msgs/Header header              # stamp: time of the odometry the realised pose is from; frame_id: "world"
geometry_msgs/Vector3 position_error  # realised minus commanded mass-centre position, world [m]
geometry_msgs/Vector3 rotation_error  # rotation vector of R_realised * R_commanded^T, world [rad]
float64 position_error_norm         # |position_error| [m]
float64 rotation_error_norm         # |rotation_error| [rad]
bool converged                      # false when forward kinematics did not converge (errors then invalid)
