# Online bag player (rcm_bag_player BAG --rate R): republishes a bag's topics, paced, with /clock, for
# nodes running with use_sim_time:=true. Units in brackets.
rcm_bag_player:
  ros__parameters:
    bag: "bags/sample"            # bag directory or .mcap file (rcm_bag_player's BAG argument)
    rate: 1.0                     # [-] playback speed, multiple of real time (> 0)
    all_topics: true              # true = republish every topic of the bag (topics is then ignored)
    topics:                       # topics to republish when all_topics is false
      - /PSM1/measured_js
      - /PSM1/jaw/measured_js
      - /endoscope/left/image_rect_color
      - /endoscope/right/image_rect_color
      - /endoscope/left/camera_info
      - /endoscope/right/camera_info
    start_offset_s: 0.0           # [s] skip this much bag time from the first message
    duration_s: 0.0               # [s] play this much bag time; 0 = to the end
    loop: false                   # restart from the beginning when done
    clock_rate_hz: 100.0          # [Hz] /clock (rosgraph_msgs/Clock) publishing rate (wall time); 0 = none
    clock_topic: /clock
    tick_period_s: 0.001          # [s] wall period of the pacing timer (message timing jitter bound)
    qos_depth: 100                # [messages] KEEP_LAST depth of each publisher (reliable)
    wait_for_subscribers_s: 0.0   # [s] before starting, wait up to this long for a subscriber on every topic
    exit_when_done: true          # shut the node down after the last message (unless loop)
    strict: true                  # false = also play truncated bags (what could be read)

# Offline replay benchmark (rcm-bench-bags): a generated bag of dVRK-like
# traffic, replayed raw and decoded.
rcm_bag_benchmark:
  ros__parameters:
    duration_s: 10.0              # [s] bag time generated
    image_rate_hz: 30.0           # [Hz] stereo image rate (each eye)
    image_width: 640              # [px]
    image_height: 512             # [px] (bgr8)
    joint_rate_hz: 200.0          # [Hz] measured_js and jaw/measured_js rate
    repeats: 3                    # [-] timed passes per mode (best reported)
    seed: 0                       # [-] rng seed of the image content
    # --tracker: a mock PSM session (config/mock_psm.yaml) rendered and tracked offline
    tracker_duration_s: 5.0       # [s] bag time
    tracker_camera_rate_hz: 30.0  # [Hz] stereo frames
    tracker_qdot: [0.05, 0.0, 0.0, 0.2, 0.0, 0.0]   # [rad/s, rad/s, m/s, rad/s, rad/s, rad/s] servo_jv

# Offline tracking (rcm-replay BAG, no DDS). Topics, synchronisation, seed and the camera and
# filter configs come from config/tracker_node.yaml (the live tracker's parameters); these add:
rcm_replay_offline:
  ros__parameters:
    pair_buffer: 4                # [-] unpaired images kept per eye while waiting for the other one
    # the recorded bags' image topics (the live tracker subscribes to {rig}/{eye}/{image} instead)
    left_image_topic: /endoscope/left/image_raw
    right_image_topic: /endoscope/right/image_raw
    sync_slop_s: 0.005            # [s] left/right images closer than this form a stereo pair
    ground_truth_tool_pose_topic: /ground_truth/PSM1/tool_pose   # reference pose (camera frame)
    match_slop_s: 0.005           # [s] an output is compared with the reference nearest in time within this
