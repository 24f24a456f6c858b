# rcm_bag_source: the mock PSM's replay mode. Serves a bag's stereo images
# (decoded to sensor_msgs/Image bgr8) + camera_info and joint states on the mock PSM's topics, so
# the live rcm_tracker and rcm_controller run on recorded data. Units in brackets.
# Run: rcm_bag_source --ros-args --params-file config/bag_source.yaml -p bag:=bags/sample
rcm_bag_source:
  ros__parameters:
    bag: "bags/sample"            # bag directory or .mcap file (relative to cwd)
    rate: 1.0                     # [-] playback speed, multiple of real time (> 0)
    # "wall": header stamps mapped onto the node clock, t_start + (stamp - bag_start) / rate (for
    # nodes on the wall clock); "bag": recorded stamps kept and /clock published (use_sim_time)
    stamps: "wall"
    mock_psm_config: mock_psm     # config/<name>.yaml: topic names, stereo rig, camera config
    serve_ground_truth: true      # also serve /ground_truth/* when the bag has them (evaluation)
    start_offset_s: 0.0           # [s] skip this much bag time from the first message
    duration_s: 0.0               # [s] serve this much bag time; 0 = to the end
    loop: false                   # restart from the beginning when done (stamps "wall" keep rising)
    clock_rate_hz: 100.0          # [Hz] /clock rate (wall time) with stamps "bag"; 0 = none
    clock_topic: /clock
    tick_period_s: 0.001          # [s] wall period of the pacing timer (message timing jitter bound)
    qos_depth: 10                 # [messages] KEEP_LAST depth of each publisher (reliable)
    wait_for_subscribers_s: 0.0   # [s] wait up to this long for subscribers on both image topics
    exit_when_done: true          # shut the node down after the last message (unless loop)
    strict: true                  # false = also serve truncated bags (what could be read)
