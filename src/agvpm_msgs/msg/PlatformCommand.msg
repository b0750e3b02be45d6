# Commanded motion of the platform: pose, twist, acceleration (and optionally jerk) of its
# mass centre. All vectors are expressed in the world frame (the paper's inertial frame n,
# z up, REP 103); the AGVs roll on the plane z = 0 through the lower leg joints.

std_msgs/Header header            # stamp: time this command is for; frame_id: "world"
geometry_msgs/Pose pose           # position: q, platform mass centre, world [m]; orientation: platform to world (x, y, z, w)
geometry_msgs/Twist twist         # linear: q_dot, world [m/s]; angular: omega_p, platform angular velocity, world [rad/s]
geometry_msgs/Accel accel         # linear: q_ddot, world [m/s^2]; angular: omega_p_dot, world [rad/s^2]
bool has_jerk                     # true when the two jerk fields below are valid
geometry_msgs/Vector3 jerk        # q_dddot, world [m/s^3] (used for the analytic steer acceleration)
geometry_msgs/Vector3 angular_jerk  # omega_p_ddot, world [rad/s^3]
