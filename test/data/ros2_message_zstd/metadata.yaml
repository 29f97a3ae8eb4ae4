rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  duration:
    nanoseconds: 850120332
  starting_time:
    nanoseconds_since_epoch: 1797294299350946516
  message_count: 496
  topics_with_message_count:
    - topic_metadata:
        name: /armature_current
        type: std_msgs/msg/Float64
        serialization_format: cdr
        offered_qos_profiles:
          - history: unknown
            depth: 10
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
        type_description_hash: ""
      message_count: 291
    - topic_metadata:
        name: /joint_states
        type: sensor_msgs/msg/JointState
        serialization_format: cdr
        offered_qos_profiles:
          - history: unknown
            depth: 10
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
        type_description_hash: ""
      message_count: 205
  compression_format: zstd
  compression_mode: MESSAGE
  relative_file_paths:
    - ros2_message_zstd_0.mcap
  files:
    - path: ros2_message_zstd_0.mcap
      starting_time:
        nanoseconds_since_epoch: 1797294299350946516
      duration:
        nanoseconds: 850120332
      message_count: 496
  custom_data: ~
  ros_distro: jazzy