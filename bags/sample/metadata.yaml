rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  relative_file_paths:
  - sample_0.mcap
  duration:
    nanoseconds: 10500000000
  starting_time:
    nanoseconds_since_epoch: 1700000000000000000
  message_count: 5679
  topics_with_message_count:
  - topic_metadata:
      name: /PSM1/measured_js
      type: sensor_msgs/msg/JointState
      serialization_format: cdr
      offered_qos_profiles: []
      type_description_hash: RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
    message_count: 1051
  - topic_metadata:
      name: /PSM1/jaw/measured_js
      type: sensor_msgs/msg/JointState
      serialization_format: cdr
      offered_qos_profiles: []
      type_description_hash: RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
    message_count: 1051
  - topic_metadata:
      name: /endoscope/left/image_raw/compressed
      type: sensor_msgs/msg/CompressedImage
      serialization_format: cdr
      offered_qos_profiles: []
      type_description_hash: RIHS01_15640771531571185e2efc8a100baf923961a4d15d5569652e6cb6691e8e371a
    message_count: 106
  - topic_metadata:
      name: /endoscope/right/image_raw/compressed
      type: sensor_msgs/msg/CompressedImage
      serialization_format: cdr
      offered_qos_profiles: []
      type_description_hash: RIHS01_15640771531571185e2efc8a100baf923961a4d15d5569652e6cb6691e8e371a
    message_count: 106
  - topic_metadata:
      name: /ground_truth/PSM1/tool_pose
      type: geometry_msgs/msg/PoseStamped
      serialization_format: cdr
      offered_qos_profiles: []
      type_description_hash: RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8
    message_count: 1051
  - topic_metadata:
      name: /endoscope/left/camera_info
      type: sensor_msgs/msg/CameraInfo
      serialization_format: cdr
      offered_qos_profiles: []
      type_description_hash: RIHS01_b3dfd68ff46c9d56c80fd3bd4ed22c7a4ddce8c8348f2f59c299e73118e7e275
    message_count: 106
  - topic_metadata:
      name: /endoscope/right/camera_info
      type: sensor_msgs/msg/CameraInfo
      serialization_format: cdr
      offered_qos_profiles: []
      type_description_hash: RIHS01_b3dfd68ff46c9d56c80fd3bd4ed22c7a4ddce8c8348f2f59c299e73118e7e275
    message_count: 106
  - topic_metadata:
      name: /PSM1/servo_jv
      type: sensor_msgs/msg/JointState
      serialization_format: cdr
      offered_qos_profiles: []
      type_description_hash: RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
    message_count: 1051
  - topic_metadata:
      name: /ground_truth/PSM1/measured_js
      type: sensor_msgs/msg/JointState
      serialization_format: cdr
      offered_qos_profiles: []
      type_description_hash: RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
    message_count: 1051
  compression_format: ''
  compression_mode: ''
  files:
  - path: sample_0.mcap
    starting_time:
      nanoseconds_since_epoch: 1700000000000000000
    duration:
      nanoseconds: 10500000000
    message_count: 5679
  custom_data:
    generator: rcm-make-sample-bag (rcm_control.bag.make_sample)
    seed: '3'
    mock_psm_config: mock_psm
    qdot: '[0.05, 0.03, 0.002, 0.3, 0.1, 0.1]'
    qdot_period_s: '10.0'
    jpeg_quality: '90'
  ros_distro: jazzy
