rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  duration:
    nanoseconds: 10000000000
  files:
  - duration:
      nanoseconds: 10000000000
    message_count: 505
    path: sim_episode_0.mcap
    starting_time:
      nanoseconds_since_epoch: 0
  message_count: 505
  relative_file_paths:
  - sim_episode_0.mcap
  starting_time:
    nanoseconds_since_epoch: 0
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 101
    topic_metadata:
      name: /quad0/lidar_slam/odom
      offered_qos_profiles: ''
      serialization_format: cdr
      type: nav_msgs/msg/Odometry
  - message_count: 101
    topic_metadata:
      name: /quad0/cloud_registered_body
      offered_qos_profiles: ''
      serialization_format: cdr
      type: sensor_msgs/msg/PointCloud2
  - message_count: 101
    topic_metadata:
      name: /quad1/lidar_slam/odom
      offered_qos_profiles: ''
      serialization_format: cdr
      type: nav_msgs/msg/Odometry
  - message_count: 101
    topic_metadata:
      name: /quad1/cloud_registered_body
      offered_qos_profiles: ''
      serialization_format: cdr
      type: sensor_msgs/msg/PointCloud2
  - message_count: 101
    topic_metadata:
      name: /quad2/lidar_slam/odom
      offered_qos_profiles: ''
      serialization_format: cdr
      type: nav_msgs/msg/Odometry
  version: 5
