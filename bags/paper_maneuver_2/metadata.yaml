rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  duration:
    nanoseconds: 4000000000
  starting_time:
    nanoseconds_since_epoch: 1735689600000000000
  message_count: 401
  topics_with_message_count:
  - topic_metadata:
      name: /platform/command
      type: agvpm_msgs/msg/PlatformCommand
      serialization_format: cdr
      offered_qos_profiles:
      - history: keep_last
        depth: 100
        reliability: reliable
        durability: volatile
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_06757ee6280f62bd7aad69b3cb9695e7c6c868149a09242684ef6ed8f33d2390
    message_count: 401
  compression_format: ''
  compression_mode: ''
  relative_file_paths:
  - paper_maneuver_2_0.mcap
  files:
  - path: paper_maneuver_2_0.mcap
    starting_time:
      nanoseconds_since_epoch: 1735689600000000000
    duration:
      nanoseconds: 4000000000
    message_count: 401
  custom_data: null
  ros_distro: jazzy
