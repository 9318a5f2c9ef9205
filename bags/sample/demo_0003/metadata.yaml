rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data:
    dlmioc_ros.sha256: "/scene 3cc2aef60e11d3e3d02ce3cd490b949dbade5738063b62bd5936a3a2309287d5\n\
      /demos/trajectory b4740f834c8e745f6b2aacf22f3a6a37d27982327f221ccd69adbf0302b2101d"
  duration:
    nanoseconds: 2480000019
  files:
  - duration:
      nanoseconds: 2480000019
    message_count: 2
    path: demo_0003.mcap
    starting_time:
      nanoseconds_since_epoch: 1700000070510000000
  message_count: 2
  relative_file_paths:
  - demo_0003.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1700000070510000000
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
