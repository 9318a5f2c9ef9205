rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data:
    dlmioc_ros.sha256: "/scene ba1066a5eb2dc395933a2010ac188320a883445b9cc560beac831a52bdfea05d\n\
      /demos/trajectory fe08d1be0bec55b3a36d6874c6d5ed9c9c022f67d387cc18a663e71ce3d2c59a"
  duration:
    nanoseconds: 2479999781
  files:
  - duration:
      nanoseconds: 2479999781
    message_count: 2
    path: demo_0006.mcap
    starting_time:
      nanoseconds_since_epoch: 1700000182020000000
  message_count: 2
  relative_file_paths:
  - demo_0006.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1700000182020000000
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
