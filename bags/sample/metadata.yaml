rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  duration:
    nanoseconds: 21000000
  starting_time:
    nanoseconds_since_epoch: 1700000000000000000
  message_count: 22
  topics_with_message_count:
    - topic_metadata:
        name: /map
        type: nav_msgs/msg/OccupancyGrid
        serialization_format: cdr
        offered_qos_profiles: []
        type_description_hash: RIHS01_8d348150c12913a31ee0ec170fbf25089e4745d17035792a1ba94d6f0bc0cfc7
      message_count: 1
    - topic_metadata:
        name: /robot1/odom
        type: nav_msgs/msg/Odometry
        serialization_format: cdr
        offered_qos_profiles: []
        type_description_hash: RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0
      message_count: 7
    - topic_metadata:
        name: /robot1/colour
        type: std_msgs/msg/String
        serialization_format: cdr
        offered_qos_profiles: []
        type_description_hash: RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18
      message_count: 7
    - topic_metadata:
        name: /robot1/dfa/step
        type: std_msgs/msg/Float64MultiArray
        serialization_format: cdr
        offered_qos_profiles: []
        type_description_hash: RIHS01_1025ddc6b9552d191f89ef1a8d2f60f3d373e28b283d8891ddcc974e8c55397f
      message_count: 7
  compression_format: ""
  compression_mode: ""
  relative_file_paths:
    - sample_0.mcap
  files:
    - path: sample_0.mcap
      starting_time:
        nanoseconds_since_epoch: 1700000000000000000
      duration:
        nanoseconds: 21000000
      message_count: 22
  custom_data: ~
  ros_distro: jazzy
