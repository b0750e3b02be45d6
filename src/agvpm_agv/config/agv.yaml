# Synchro-drive AGV parameters (agvpm_agv.AgvParams, AgvLimits), SI units.
# Read by the driver node as the ROS parameters agv.* and agv_limits.*, and offline by
# AgvParams.from_yaml / AgvLimits.from_yaml. Omitted keys take the dataclass defaults;
# the values below are those defaults.
/**:
  ros__parameters:
    agv:
      wheel_radius: 0.02          # r_wheel [m]
      wheel_mass: 0.05            # one wheel [kg]
      # wheel_inertia_axial / wheel_inertia_diametral [kg m^2]: omitted, thin uniform
      # disc (m r^2 / 2 and m r^2 / 4)
      body_mass: 1.0              # AGV body without wheels [kg]
      # wheel_positions [m], x0 y0 x1 y1 x2 y2 in the AGV body frame (parallel to world,
      # origin at b_i); omitted: radius footprint_radius - wheel_radius at 90/210/330 deg
      footprint_radius: 0.05      # body and steered wheels fit in this radius about b_i [m]
      hold_speed: 0.001           # hold the wheel heading below this speed [m/s]
      reverse_drive: true         # reverse the drive rather than steer by more than 90 deg
    agv_limits:
      max_speed: 1.5              # [m/s]
      max_acceleration: 5.0       # [m/s^2]
      max_steer_rate: 10.0        # [rad/s]
      max_steer_acceleration: 100.0  # [rad/s^2]
      max_drive_torque: 0.5       # at the wheel axles [N m]
      max_steer_torque: 0.05      # at the steering axes [N m]
