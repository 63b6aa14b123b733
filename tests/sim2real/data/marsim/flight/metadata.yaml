rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  duration:
    nanoseconds: 4067041636
  files:
  - duration:
      nanoseconds: 4067041636
    message_count: 244
    path: flight_0.mcap
    starting_time:
      nanoseconds_since_epoch: 1700000000049999952
  message_count: 244
  relative_file_paths:
  - flight_0.mcap
  starting_time:
    nanoseconds_since_epoch: 1700000000049999952
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 41
    topic_metadata:
      name: /quad_0/cloud_registered_body
      offered_qos_profiles: ''
      serialization_format: cdr
      type: sensor_msgs/msg/PointCloud2
  - message_count: 41
    topic_metadata:
      name: /quad_1/cloud_registered_body
      offered_qos_profiles: ''
      serialization_format: cdr
      type: sensor_msgs/msg/PointCloud2
  - message_count: 81
    topic_metadata:
      name: /quad_1/lidar_slam/odom
      offered_qos_profiles: ''
      serialization_format: cdr
      type: nav_msgs/msg/Odometry
  - message_count: 81
    topic_metadata:
      name: /quad_0/lidar_slam/odom
      offered_qos_profiles: ''
      serialization_format: cdr
      type: nav_msgs/msg/Odometry
  version: 5
