# Load one leg puts on its AGV (massless legs, platform inverse dynamics with gravity).

std_msgs/Header header            # stamp: stamp of the platform command; frame_id: "world"
uint8 agv                         # AGV index 1..3
geometry_msgs/Vector3 force       # force the leg applies to the AGV at b_i, world [N]; force.z < 0 while the leg pushes down
geometry_msgs/Vector3 moment      # moment the leg applies to the AGV through its revolute joint, world [N m]; zero for layout ball_bottom
float64 normal_force              # -force.z, positive while the leg presses the AGV onto the floor [N]
float64 friction_required         # mu = |force_xy| / normal_force, friction coefficient the floor must supply [1]; +inf at lift-off
float64 leg_angle                 # beta_i (layout ball_top) or zeta_i (layout ball_bottom) [rad]
float64 leg_elevation             # angle of the leg above the floor plane [rad] (= beta_i for ball_top)
