rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  duration:
    nanoseconds: 4067041636
  files:
  - duration:
      nanoseconds: 4067041636
    message_count: 122
    path: uav1_0.mcap
    starting_time:
      nanoseconds_since_epoch: 1700000000049999952
  message_count: 122
  relative_file_paths:
  - uav1_0.mcap
  starting_time:
    nanoseconds_since_epoch: 1700000000049999952
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 41
    topic_metadata:
      name: /lidar/points_body
      offered_qos_profiles: ''
      serialization_format: cdr
      type: sensor_msgs/msg/PointCloud2
  - message_count: 81
    topic_metadata:
      name: /uav1/state_estimation/odom
      offered_qos_profiles: ''
      serialization_format: cdr
      type: nav_msgs/msg/Odometry
  version: 5
