# Parameters of the MCAP bag recorder node (rcm_recorder) and of rcm_control.bag.writer.BagWriter.
# Load with: rcm_recorder --ros-args --params-file config/recorder.yaml
rcm_recorder:
  ros__parameters:
    output_dir: "bags"            # directory in which new bag directories are created (relative to cwd)
    bag_name: "auto"              # bag directory name; "auto" = rcm_<YYYY_MM_DD-HH_MM_SS> (rosbag2 style)
    # Topics to record, "<topic>" (type discovered from the ROS graph) or "<topic>=<pkg>/msg/<Type>"
    # (type given, e.g. "/PSM1/measured_js=sensor_msgs/msg/JointState").
    topics:
      - /PSM1/measured_js
      - /PSM1/jaw/measured_js
      - /PSM1/setpoint_js
      - /PSM1/measured_cp
      - /PSM1/local/measured_cp
      - /PSM1/servo_jv
      - /PSM1/servo_jp
      - /PSM1/operating_state       # crtk_msgs/msg/OperatingState (latched)
      - /PSM1/state_command         # crtk_msgs/msg/StringStamped
      - /PSM1/error                 # std_msgs/msg/String (latched), as warning and tool_type
      - /PSM1/warning
      - /PSM1/tool_type
      - /endoscope/left/image_rect_color
      - /endoscope/right/image_rect_color
      - /endoscope/left/camera_info
      - /endoscope/right/camera_info
      - /rcm_tracker/lumped_error
      - /rcm_tracker/in_view_correction
      - /rcm_tracker/tool_pose
      - /ground_truth/PSM1/measured_js
      - /ground_truth/PSM1/tool_pose
    all_topics: false             # true = record every topic seen in the graph (topics is then ignored)
    discovery_period_s: 0.5       # [s] period of the graph scan that subscribes to newly seen topics
    # [messages] KEEP_LAST depth of each raw subscription. Deep on purpose: a sample lost on the
    # wire (e.g. SHM buffers full under image traffic) stalls in-order reliable delivery until the
    # next heartbeat (Fast DDS: ~3 s), and the backlog then arrives at once; it must fit here.
    qos_depth: 1000
    qos_reliability: "auto"       # "reliable", "best_effort", or "auto" (best_effort if any publisher is)
    # Splitting, as rosbag2 does: a new <bag>_<i>.mcap file inside the same bag directory.
    max_file_size_mb: 1024.0      # [MiB] split when a storage file grows past this; 0 = never
    max_file_duration_s: 0.0      # [s] split when a file spans more than this (message time); 0 = never
    # Crash safety: every flush_period_s the pending MCAP chunk is written out and metadata.yaml
    # updated, so a crash (SIGKILL, power kept) loses at most this much data; `rcm-bag repair` then
    # rewrites the footerless file.
    flush_period_s: 1.0           # [s] must be > 0
