rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data: null
  duration:
    nanoseconds: 5207000000
  files:
  - duration:
      nanoseconds: 5207000000
    message_count: 527
    path: block_stacking.mcap
    starting_time:
      nanoseconds_since_epoch: 1766000000000000000
  message_count: 527
  relative_file_paths:
  - block_stacking.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1766000000000000000
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 1
    topic_metadata:
      name: /tf_static
      offered_qos_profiles: ''
      serialization_format: cdr
      type: tf2_msgs/msg/TFMessage
      type_description_hash: 
        RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087
  - message_count: 1
    topic_metadata:
      name: /camera/camera/extrinsics/depth_to_color
      offered_qos_profiles: ''
      serialization_format: cdr
      type: realsense2_camera_msgs/msg/Extrinsics
      type_description_hash: 
        RIHS01_5b651f221fc70fae909dda72e6c0470805a1860616ab829d88858482343dc65a
  - message_count: 105
    topic_metadata:
      name: /camera/camera/color/image_raw/compressed
      offered_qos_profiles: ''
      serialization_format: cdr
      type: sensor_msgs/msg/CompressedImage
      type_description_hash: 
        RIHS01_15640771531571185e2efc8a100baf923961a4d15d5569652e6cb6691e8e371a
  - message_count: 105
    topic_metadata:
      name: /camera/camera/color/camera_info
      offered_qos_profiles: ''
      serialization_format: cdr
      type: sensor_msgs/msg/CameraInfo
      type_description_hash: 
        RIHS01_b3dfd68ff46c9d56c80fd3bd4ed22c7a4ddce8c8348f2f59c299e73118e7e275
  - message_count: 105
    topic_metadata:
      name: /camera/camera/color/metadata
      offered_qos_profiles: ''
      serialization_format: cdr
      type: realsense2_camera_msgs/msg/Metadata
      type_description_hash: 
        RIHS01_83ba3fb1bb8c4e2ac17d181375dfddcbcb01e493d696facdc5c6c01409b3ce9e
  - message_count: 105
    topic_metadata:
      name: /joint_states
      offered_qos_profiles: ''
      serialization_format: cdr
      type: sensor_msgs/msg/JointState
      type_description_hash: 
        RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
  - message_count: 105
    topic_metadata:
      name: /camera/camera/aligned_depth_to_color/image_raw/compressedDepth
      offered_qos_profiles: ''
      serialization_format: cdr
      type: sensor_msgs/msg/CompressedImage
      type_description_hash: 
        RIHS01_15640771531571185e2efc8a100baf923961a4d15d5569652e6cb6691e8e371a
  version: 8
