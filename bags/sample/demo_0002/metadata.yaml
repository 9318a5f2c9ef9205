rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data:
    dlmioc_ros.sha256: "/scene 52a1496ceae70825c374fc81339f60e1de082c42a010d5df5a2f0482d0f4c413\n\
      /demos/trajectory 228b6782be783140a695eb25d358f316758312aaa4559b726e342284834352c4"
  duration:
    nanoseconds: 2509999990
  files:
  - duration:
      nanoseconds: 2509999990
    message_count: 2
    path: demo_0002.mcap
    starting_time:
      nanoseconds_since_epoch: 1700000027490000000
  message_count: 2
  relative_file_paths:
  - demo_0002.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1700000027490000000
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
