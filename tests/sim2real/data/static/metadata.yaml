rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  duration:
    nanoseconds: 1000000000
  files:
  - duration:
      nanoseconds: 1000000000
    message_count: 55
    path: static_0.mcap
    starting_time:
      nanoseconds_since_epoch: 100000000000
  message_count: 55
  relative_file_paths:
  - static_0.mcap
  starting_time:
    nanoseconds_since_epoch: 100000000000
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 11
    topic_metadata:
      name: /quad0/lidar_slam/odom
      offered_qos_profiles: ''
      serialization_format: cdr
      type: nav_msgs/msg/Odometry
  - message_count: 11
    topic_metadata:
      name: /quad1/lidar_slam/odom
      offered_qos_profiles: ''
      serialization_format: cdr
      type: nav_msgs/msg/Odometry
  - message_count: 11
    topic_metadata:
      name: /quad2/lidar_slam/odom
      offered_qos_profiles: ''
      serialization_format: cdr
      type: nav_msgs/msg/Odometry
  - message_count: 11
    topic_metadata:
      name: /quad0/cloud_registered_body
      offered_qos_profiles: ''
      serialization_format: cdr
      type: sensor_msgs/msg/PointCloud2
  - message_count: 11
    topic_metadata:
      name: /quad1/cloud_registered_body
      offered_qos_profiles: ''
      serialization_format: cdr
      type: sensor_msgs/msg/PointCloud2
  version: 5
