rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  duration:
    nanoseconds: 4060795307
  files:
  - duration:
      nanoseconds: 4060795307
    message_count: 81
    path: uav2_0.mcap
    starting_time:
      nanoseconds_since_epoch: 1700000000043277979
  message_count: 81
  relative_file_paths:
  - uav2_0.mcap
  starting_time:
    nanoseconds_since_epoch: 1700000000043277979
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 81
    topic_metadata:
      name: /Odometry
      offered_qos_profiles: ''
      serialization_format: cdr
      type: nav_msgs/msg/Odometry
  version: 5
