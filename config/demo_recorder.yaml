# The recorder of `make demo`: every joint, command, tracker and ground-truth topic, without the raw
# images (2 x 640 x 512 x 3 bytes at 30 Hz would be ~60 MB/s) and the poses derived from
# measured_js (setpoint_js, measured_cp): the recorder shares 2 cores with the loop. Other keys as
# config/recorder.yaml.
rcm_recorder:
  ros__parameters:
    output_dir: "out/demo/bags"   # overridden by the demo with its --out directory
    bag_name: "auto"              # overridden by the demo with the controller's name
    topics:
      - /PSM1/measured_js
      - /PSM1/servo_jv
      - /rcm_tracker/lumped_error
      - /rcm_tracker/in_view_correction
      - /rcm_tracker/tool_pose
      - /rcm_controller/goal
      - /rcm_controller/status
      - /ground_truth/PSM1/tool_pose
      - /ground_truth/PSM1/jaw_tip_pose
      - /PSM1/operating_state
      - /diagnostics                # the tracker's and controller's status (1 Hz)
    all_topics: false
    discovery_period_s: 0.5       # [s]
    qos_depth: 1000               # [messages] deep: a reliable re-send burst after a lost sample must fit
    qos_reliability: "auto"
    max_file_size_mb: 256.0       # [MiB]
    max_file_duration_s: 0.0      # [s] 0 = never
    flush_period_s: 1.0           # [s]
