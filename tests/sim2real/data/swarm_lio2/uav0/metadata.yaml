rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  duration:
    nanoseconds: 4054651022
  files:
  - duration:
      nanoseconds: 4054651022
    message_count: 123
    path: uav0_0.mcap
    starting_time:
      nanoseconds_since_epoch: 1700000000000000000
  message_count: 123
  relative_file_paths:
  - uav0_0.mcap
  starting_time:
    nanoseconds_since_epoch: 1700000000000000000
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 1
    topic_metadata:
      name: /tf_static
      offered_qos_profiles: ''
      serialization_format: cdr
      type: tf2_msgs/msg/TFMessage
  - message_count: 41
    topic_metadata:
      name: /cloud_registered_body
      offered_qos_profiles: ''
      serialization_format: cdr
      type: sensor_msgs/msg/PointCloud2
  - message_count: 81
    topic_metadata:
      name: /lidar_slam/odom
      offered_qos_profiles: ''
      serialization_format: cdr
      type: nav_msgs/msg/Odometry
  version: 5
