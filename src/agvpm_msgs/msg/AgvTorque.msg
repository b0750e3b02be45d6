# Motor torques one synchro-drive AGV needs for the commanded motion (inverse dynamics, paper eq 38).

std_msgs/Header header            # stamp: stamp of the platform command
uint8 agv                         # AGV index 1..3
float64 drive_torque              # tau_theta, the one drive motor turning all three wheels, positive accelerates drive_rate positive [N m]
float64 steer_torque              # tau_psi, the one steer motor turning all three wheels about n3, positive accelerates steer_rate positive [N m]
