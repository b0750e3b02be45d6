# Mechanism geometry of the paper's simulated platform (Rekleitis, Nahon, Saha, section 4).
# Read by agvpm_kinematics.Mechanism.from_yaml (plain mapping or ROS 2 parameter file).
/**:
  ros__parameters:
    layout: ball_bottom                   # 'ball_top' (paper 2.1) or 'ball_bottom' (paper 2.2)
    leg_length: [0.2, 0.2, 0.2]           # l_i, joint centre to joint centre [m]
    attach_radius: 0.06                   # upper joint centres on this circle, platform frame [m]
    attach_azimuth_deg: [90.0, 210.0, 330.0]  # phi_i from k1 toward k2 [deg]
    attach_height: 0.0                    # along k3 from the mass centre [m]
    # leg_plane_angle_deg: [...]          # alpha_i from n2 (k2) toward n1 (k1) [deg];
                                          # default radial, legs leaning outward
