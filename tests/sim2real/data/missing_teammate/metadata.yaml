rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  duration:
    nanoseconds: 4073763609
  files:
  - duration:
      nanoseconds: 4073763609
    message_count: 284
    path: missing_teammate_0.mcap
    starting_time:
      nanoseconds_since_epoch: 1700000000043277979
  message_count: 284
  relative_file_paths:
  - missing_teammate_0.mcap
  starting_time:
    nanoseconds_since_epoch: 1700000000043277979
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 81
    topic_metadata:
      name: /quad2/lidar_slam/odom
      offered_qos_profiles: ''
      serialization_format: cdr
      type: nav_msgs/msg/Odometry
  - message_count: 41
    topic_metadata:
      name: /quad0/cloud_registered_body
      offered_qos_profiles: ''
      serialization_format: cdr
      type: sensor_msgs/msg/PointCloud2
  - message_count: 81
    topic_metadata:
      name: /quad1/lidar_slam/odom
      offered_qos_profiles: ''
      serialization_format: cdr
      type: nav_msgs/msg/Odometry
  - message_count: 81
    topic_metadata:
      name: /quad0/lidar_slam/odom
      offered_qos_profiles: ''
      serialization_format: cdr
      type: nav_msgs/msg/Odometry
  version: 5
