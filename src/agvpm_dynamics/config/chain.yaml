# Parameters of the full inverse chain (agvpm_dynamics.chain.ChainConfig), SI units.
# One ROS 2 parameters file, one section per part; read offline by ChainConfig.from_yaml and
# by nodes as the ROS parameters mechanism.*, platform.*, agv.*, agv_limits.*, limits.*.
# Omitted keys take the dataclass defaults; the values below are those defaults (the paper's
# simulated mechanism, section 4).
/**:
  ros__parameters:
    mechanism:                    # agvpm_kinematics.Mechanism.from_dict
      layout: ball_bottom         # ball_top (paper 2.1) or ball_bottom (paper 2.2)
      leg_length: 0.2             # l_i [m], one number or three
      attach_radius: 0.06         # upper joints on a circle in the platform frame [m]
      attach_azimuth_deg: [90.0, 210.0, 330.0]  # from k1 toward k2 [deg]
      attach_height: 0.0          # along k3 from the mass centre [m]
      # leg_plane_angle_deg: [alpha_1, alpha_2, alpha_3] [deg]; omitted: radial, leaning out
    platform:                     # agvpm_dynamics.PlatformParams
      mass: 0.8                   # [kg]
      # inertia about the mass centre, platform frame, row-major [kg m^2]: solid cylinder
      # r = 0.06 m, thickness 0.01 m: m (3 r^2 + h^2) / 12 and m r^2 / 2
      inertia: [0.00072666666666666671, 0.0, 0.0,
                0.0, 0.00072666666666666671, 0.0,
                0.0, 0.0, 0.0014400000000000001]
      gravity: [0.0, 0.0, -9.81]  # world [m/s^2] (the paper's eq 27 omits it)
    agv:                          # agvpm_agv.AgvParams
      wheel_radius: 0.02          # r_wheel [m]
      wheel_mass: 0.05            # one wheel [kg]
      body_mass: 1.0              # AGV body without wheels [kg]
      footprint_radius: 0.05      # [m]
      hold_speed: 0.001           # hold the wheel heading below this speed [m/s]
      reverse_drive: true         # reverse the drive rather than steer by more than 90 deg
    agv_limits:                   # agvpm_agv.AgvLimits
      max_speed: 1.5              # [m/s]
      max_acceleration: 5.0       # [m/s^2]
      max_steer_rate: 10.0        # [rad/s]
      max_steer_acceleration: 100.0  # [rad/s^2]
      max_drive_torque: 0.5       # at the wheel axles [N m]
      max_steer_torque: 0.05      # at the steering axes [N m]
    limits:                       # agvpm_dynamics.DynamicsLimits
      max_mu: 1.0                 # largest friction coefficient relied on (paper 4.1) [-]
      max_condition: 1000.0       # of the dimensionless leg-force matrix [-]
