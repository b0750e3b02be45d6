# State of the motion-base controller: published at once on every refusal and change of state
# or code, otherwise at most at status_rate_hz while commands arrive (parameter, default 50 Hz).

uint8 OK = 0                      # commands are executed as given
uint8 LIMITED = 1                 # executing, but a margin is small (see reason)
uint8 REJECTED = 2                # the last command was refused; the AGVs hold or decelerate smoothly
uint8 STOPPED = 3                 # soft stop (stop request or command timeout); AGVs at or coming to rest
uint8 FAULT = 4                   # a driver is missing or reports a fault

std_msgs/Header header            # stamp: time of this status
uint8 state                       # one of the constants above
string reason                     # human-readable reason for the state, empty when OK
string code                       # machine-readable reason, e.g. "non_finite", "unreachable", "friction_limit", "" when OK
builtin_interfaces/Time last_command_stamp  # stamp of the last command received
uint64 commands_received          # since start
uint64 commands_rejected          # since start
float64 max_friction_required     # max mu over the three AGVs for the last executed command [1]
float64 min_leg_elevation         # min leg elevation over the three legs for the last executed command [rad]
