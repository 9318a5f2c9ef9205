rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data:
    dlmioc_ros.sha256: "/scene 24c038fc62f5d9fbd0ef40df4b1d3c9d5f6adfb80e4eda83d5d88f0ae35049e0\n\
      /demos/trajectory 1d532da9de3842c61b24cba6969a6659dbf2b28582e85de08979b162a529fa1e"
  duration:
    nanoseconds: 2480000019
  files:
  - duration:
      nanoseconds: 2480000019
    message_count: 2
    path: demo_0005.mcap
    starting_time:
      nanoseconds_since_epoch: 1700000149170000000
  message_count: 2
  relative_file_paths:
  - demo_0005.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1700000149170000000
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 1
    topic_metadata:
      name: /scene
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 0
          sec: 0
        depth: 1
        durability: transient_local
        history: keep_last
        lifespan:
          nsec: 0
          sec: 0
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 0
          sec: 0
        reliability: reliable
      serialization_format: cdr
      type: visualization_msgs/msg/MarkerArray
      type_description_hash: 
        RIHS01_86cb8800b6fb05b5eff1abd7a56f62a5641d3ae9a1c29e78e67e704f1d067dcf
  - message_count: 1
    topic_metadata:
      name: /demos/trajectory
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 0
          sec: 0
        depth: 200
        durability: volatile
        history: keep_last
        lifespan:
          nsec: 0
          sec: 0
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 0
          sec: 0
        reliability: reliable
      serialization_format: cdr
      type: trajectory_msgs/msg/JointTrajectory
      type_description_hash: 
        RIHS01_179b33eba59d676f6d967ac71fe35e7ca2f64b2f3928f4a018cec115e213796e
  version: 9
