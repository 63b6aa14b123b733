rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data: null
  duration:
    nanoseconds: 4067041636
  files:
  - duration:
      nanoseconds: 4067041636
    message_count: 122
    path: uav1.db3
    starting_time:
      nanoseconds_since_epoch: 1700000000049999952
  message_count: 122
  relative_file_paths:
  - uav1.db3
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1700000000049999952
  storage_identifier: sqlite3
  topics_with_message_count:
  - message_count: 41
    topic_metadata:
      name: /cloud_registered_body
      offered_qos_profiles: ''
      serialization_format: cdr
      type: sensor_msgs/msg/PointCloud2
      type_description_hash: 
        RIHS01_9198cabf7da3796ae6fe19c4cb3bdd3525492988c70522628af5daa124bae2b5
  - message_count: 81
    topic_metadata:
      name: /Odometry
      offered_qos_profiles: ''
      serialization_format: cdr
      type: nav_msgs/msg/Odometry
      type_description_hash: 
        RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0
  version: 8
