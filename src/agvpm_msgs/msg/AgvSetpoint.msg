# Motion setpoint for one synchro-drive AGV (i = 1..3), computed from one platform command.

uint8 MODE_TRACK = 0              # follow the setpoint
uint8 MODE_HOLD = 1               # command refused: holding / decelerating smoothly, see /platform/status
uint8 MODE_STOP = 2               # soft stop (request or command timeout): decelerating to rest

std_msgs/Header header            # stamp: stamp of the platform command; frame_id: "world"
uint8 agv                         # AGV index 1..3
uint8 mode                        # one of MODE_*
geometry_msgs/Point position      # b_i, centre of the lower leg joint (AGV reference point), world [m], z = 0
geometry_msgs/Vector3 velocity    # b_i_dot, world [m/s]
geometry_msgs/Vector3 acceleration  # b_i_ddot, world [m/s^2]
float64 steer_angle               # wheel heading, counter-clockwise about n3 from n1 (REP 103) [rad]; the paper's psi (from n2 toward n1) is pi/2 - steer_angle; continuous (not wrapped)
float64 steer_rate                # d(steer_angle)/dt [rad/s] (= -psi_dot)
float64 steer_acceleration        # d2(steer_angle)/dt2 [rad/s^2]
float64 drive_rate                # theta_dot, wheel spin rate, signed; b_dot = wheel_radius * drive_rate * (cos steer_angle, sin steer_angle) [rad/s]
float64 drive_acceleration        # theta_ddot [rad/s^2]
