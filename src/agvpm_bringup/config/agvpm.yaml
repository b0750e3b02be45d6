# The agvpm suite's parameter file: every node of the suite (controller, AGV drivers,
# observer, maneuver publisher) and every offline tool (analysis, plots) reads this one file.
# ROS 2 parameters format; nested sections become the parameters mechanism.*, platform.*,
# agv.*, agv_limits.*, limits.*, workspace.*, controller.*. SI units; omitted keys take the
# library defaults, which are the values written here (the paper's mechanism, section 4).
# Write floats with a decimal point (1.0, not 1).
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
    workspace:                    # agvpm_kinematics.WorkspaceLimits
      min_leg_angle_deg: 45.0     # smallest leg elevation above the floor (paper 4.1) [deg]
      min_agv_distance: 0.1       # smallest distance between two AGV reference points [m]
    controller:                   # agvpm_bringup.governor.GovernorParams
      command_timeout: 0.25       # soft stop without a command this long; largest stamp step [s]
      quaternion_tolerance: 0.001 # refuse | |q| - 1 | above this; normalise below [-]
      max_stamp_lead: 2.0         # refuse stamps further ahead of the controller's clock [s]
      stop_deceleration: 0.5      # soft stop, platform mass centre [m/s^2]
      stop_angular_deceleration: 2.0  # soft stop, platform rotation [rad/s^2]
      stop_jerk: 20.0             # soft stop: rate of change of the acceleration [m/s^3]
      stop_angular_jerk: 80.0     # soft stop: ... of the angular acceleration [rad/s^3]
      blend_frequency: 6.0        # blend back into the command stream: triple pole [rad/s]
      blend_max_speed: 0.2        # [m/s] relative to the command's (horizontal, vertical)
      blend_max_angular_speed: 0.5  # [rad/s] relative to the command's
      blend_max_acceleration: 1.0 # [m/s^2] on top of the command's
      blend_max_angular_acceleration: 4.0  # [rad/s^2]
      blend_max_jerk: 10.0        # [m/s^3] on top of the command's
      blend_max_angular_jerk: 40.0  # [rad/s^3]
      blend_position_tolerance: 0.0002  # blend ends below these errors [m]
      blend_rotation_tolerance: 0.0002  # [rad]
      blend_velocity_tolerance: 0.002   # [m/s] and [rad/s]
      blend_acceleration_tolerance: 0.02  # [m/s^2] and [rad/s^2]
      max_step: 0.002             # integration step of the brake and the blend [s]
      max_agv_jerk: 100.0         # AGV setpoints: largest change of rolling acceleration [m/s^3]
    # node-specific parameters (each node reads its own)
    controller_rate_hz: 100.0     # controller: soft-stop / timeout loop [Hz]
    markers_rate_hz: 10.0         # controller: /platform/markers [Hz]
    status_rate_hz: 50.0          # controller: /platform/status while nothing changes (0: per command) [Hz]
    driver_timeout: 0.5           # controller: report a silent AGV driver after [s]
    initial_heading_deg: 0.0      # controller: wheel heading before the drivers report [deg]
    compiled_chain: true          # controller: chain compiled by numba (false: Python floats)
    control_rate_hz: 200.0        # agv_driver: hardware update rate [Hz]
    odom_rate_hz: 50.0            # agv_driver: odometry and joint states [Hz]
    setpoint_timeout: 0.5         # agv_driver: stop the AGV without setpoints for [s]
    position_gain: 4.0            # agv_driver: along-track position feedback [1/s]
    cross_track_gain: 2.0         # agv_driver: Stanley cross-track steering gain [1/s]
    observer_rate_hz: 50.0        # observer: /platform/realized [Hz]
    observer_max_odometry_spread_s: 0.2  # observer: no realised pose from odometries further apart [s]
