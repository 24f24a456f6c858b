# rcm-fault-campaign: faults injected into the running processes (mock PSM, tracker, controller,
# recorder) on loopback DDS while the arm moves towards a goal. Units in brackets.
campaign:
  seed: 5                           # [-] goals: random directions
  startup_timeout_s: 90.0           # [s] nodes up, arm enabled + homed, tracker publishing
  goal_distance_m: [0.010, 0.030]   # [m] each goal this far from the tool tip's pose at the first fault
                                    #   (random direction; a fixed centre, so goals do not random-walk)
  goal_image_margin_px: 80.0        # [px] ... and projecting into both images this far from the border
  goal_draws: 1000                  # [-] a goal out of view is drawn again, up to this often
  inject_after_s: 0.2               # [s] the fault starts at least this long after the goal ...
  moving_timeout_s: 5.0             # [s] ... at the first fresh non-zero command after that (the arm
                                    #   moving), waited for up to this long
  recover_timeout_s: 25.0           # [s] after the fault clears: time to reach the goal again
  settle_s: 1.0                     # [s] the true error is read this long after the first goal_reached
                                    #   after the fault cleared
  success_tolerance_m: 0.002        # [m] recovered: that true error is below this (the tracker std
                                    #   above which the controller withholds goal_reached)
  restart_wait_s: 1.0               # [s] a killed process is restarted after this pause
  goal_resends: 3                   # [-] as a user: re-send the goal up to 3 times after the fault ...
  resend_wait_s: 1.0                # [s] ... each time the controller has not moved on it for 1 s
  zero_velocity: 1.0e-9             # [rad/s, m/s] a command with every |qdot_i| below is a stop
  status_after_clear_s: 0.5         # [s] statuses and tracker messages this long after the fault clears
                                    #   still count as the fault's
  silence_s: 0.05                   # [s] no servo_jv for this long counts as a withheld command
  stop_deadline_s: 0.7              # [s] a fault that must stop the arm must do so within this
  load_processes: 2                 # [-] CPU-bound processes of the load fault (one per core)
  camera_rate_hz: 15.0              # [Hz] the mock's stereo camera, as in the demo (config/demo.yaml)
  enable_retry_s: 2.0               # [s] enable + home re-sent this often while the arm is not ready
  estimate_fresh_s: 1.0             # [s] ready for a fault: the last lumped error is younger than this
  wild_estimate_rate_hz: 30.0       # [Hz] a wild tracker's publish rate during its fault
  spin_step_s: 0.005                # [s] the probe's executor wait per spin
  # the recorder's topics (config/demo_recorder.yaml without the ground truth, which the campaign's
  # probe records itself: 200 messages/s less on a 2-core machine the tracker needs)
  recorded_topics: [/PSM1/measured_js, /PSM1/servo_jv, /rcm_tracker/lumped_error, /rcm_controller/goal,
                    /rcm_controller/status, /PSM1/operating_state, /diagnostics]
  # topics carried through a relay process (rcm_relay) so that transport faults can be injected;
  # <name>: [topic, message type]; the publishing node's topic is remapped to /rcm_relay<topic>
  relayed:
    measured_js: [/PSM1/measured_js, sensor_msgs/msg/JointState, mock_psm]
    lumped_error: [/rcm_tracker/lumped_error, geometry_msgs/msg/TransformStamped, rcm_tracker]
    left_image: [/endoscope/left/image_rect_color, sensor_msgs/msg/Image, mock_psm]
    right_image: [/endoscope/right/image_rect_color, sensor_msgs/msg/Image, mock_psm]

# Each fault: kind = signal (SIGSTOP for duration_s, then SIGCONT) | kill (SIGKILL, restart after
# restart_wait_s) | relay (the relays of `topics` get `relay` settings, config/relay.yaml, for duration_s) |
# load (load_processes busy loops) | wild_estimate (the lumped error jumped by jump_m / jump_rad,
# published for duration_s) | hide_tool (the mock PSM's camera sees no tool for duration_s: it left the view);
# expect = stop (the command must be zero or withheld within stop_deadline_s) | continue.
faults:
  - {name: tracker frozen, kind: signal, target: rcm_tracker, duration_s: 2.0, expect: stop}
  - {name: tracker killed, kind: kill, target: rcm_tracker, expect: stop}
  - {name: controller frozen, kind: signal, target: rcm_controller, duration_s: 1.0, expect: stop}
  - {name: controller killed, kind: kill, target: rcm_controller, expect: stop}
  - {name: mock frozen, kind: signal, target: mock_psm, duration_s: 1.0, expect: stop}
  - {name: recorder frozen, kind: signal, target: rcm_recorder, duration_s: 2.0, expect: continue}
  - {name: joint states stop, kind: relay, topics: measured_js, duration_s: 1.0, expect: stop,
     relay: {mode: stop}}
  - {name: joint states 50 ms late, kind: relay, topics: measured_js, duration_s: 3.0, expect: continue,
     relay: {delay_s: 0.05}}
  - {name: joint states 10 % dropped, kind: relay, topics: measured_js, duration_s: 3.0, expect: continue,
     relay: {drop_fraction: 0.1}}
  - {name: joint states jitter 0-30 ms, kind: relay, topics: measured_js, duration_s: 3.0, expect: continue,
     relay: {delay_jitter_s: 0.03}}
  - {name: joint states reordered + duplicated, kind: relay, topics: measured_js, duration_s: 3.0,
     expect: continue, relay: {reorder_fraction: 0.1, duplicate_fraction: 0.1}}
  - {name: joint stamps 0.5 s behind, kind: relay, topics: measured_js, duration_s: 2.0, expect: stop,
     relay: {stamp_offset_s: -0.5}}
  - {name: joint stamps 0.5 s ahead, kind: relay, topics: measured_js, duration_s: 2.0, expect: stop,
     relay: {stamp_offset_s: 0.5}}
  - {name: lumped error stops, kind: relay, topics: lumped_error, duration_s: 2.0, expect: stop,
     relay: {mode: stop}}
  - {name: lumped error 100 ms late, kind: relay, topics: lumped_error, duration_s: 3.0,
     expect: continue, relay: {delay_s: 0.1}}
  - {name: joint reading NaN, kind: relay, topics: measured_js, duration_s: 1.0, expect: stop,
     relay: {corrupt: nan, corrupt_index: 3}}
  - {name: joint names swapped, kind: relay, topics: measured_js, duration_s: 1.0, expect: stop,
     relay: {corrupt: wrong_names, corrupt_index: 0}}
  - {name: joint reading short, kind: relay, topics: measured_js, duration_s: 1.0, expect: stop,
     relay: {corrupt: short}}
  - {name: roll reading jumps 5 deg, kind: relay, topics: measured_js, duration_s: 2.0, expect: stop,
     relay: {corrupt: jump, corrupt_index: 3, corrupt_size: 0.0873}}
  - {name: camera frames stop, kind: relay, topics: [left_image, right_image], duration_s: 2.0,
     expect: stop, relay: {mode: stop}}
  - {name: left camera stops, kind: relay, topics: left_image, duration_s: 2.0, expect: stop,
     relay: {mode: stop}}
  - {name: camera frozen, kind: relay, topics: [left_image, right_image], duration_s: 2.0,
     expect: stop, relay: {mode: freeze}}
  - {name: black frames 1 s, kind: relay, topics: [left_image, right_image], duration_s: 1.0,
     expect: stop, relay: {corrupt: black}}
  - {name: saturated frames 1 s, kind: relay, topics: [left_image, right_image], duration_s: 1.0,
     expect: stop, relay: {corrupt: saturated}}
  - {name: blurred frames 2 s, kind: relay, topics: [left_image, right_image], duration_s: 2.0,
     expect: continue, relay: {corrupt: blur, corrupt_size: 7.0}}
  - {name: tool leaves the view, kind: hide_tool, duration_s: 2.0, expect: stop}
  - {name: recorder killed, kind: kill, target: rcm_recorder, expect: continue}
  - {name: mock killed, kind: kill, target: mock_psm, expect: stop}
  - {name: wild estimate 5 cm, kind: wild_estimate, duration_s: 1.0, jump_m: 0.05, jump_rad: 0.0,
     expect: stop}
  - {name: wild estimate 30 deg, kind: wild_estimate, duration_s: 1.0, jump_m: 0.0, jump_rad: 0.5236,
     expect: stop}
  - {name: CPU load on both cores, kind: load, duration_s: 10.0, expect: continue}

# rcm-soak: the nodes at their defaults, goals cycling near the tool's start pose (no faults).
soak:
  minutes: 30.0                     # [min] (make test runs a 2-minute version)
  goal_radius_m: 0.03               # [m] goals within this distance of the start pose
  reach_timeout_s: 20.0             # [s] a goal not reached within this is a miss
  success_tolerance_m: 0.001        # [m] true error below this is a success
  max_memory_growth_mb: 20.0        # [MB] resident memory growth allowed per process
  checked_topics: [/PSM1/measured_js, /PSM1/servo_jv]   # bag counts checked against the probe's ...
  bag_margin_s: 5.0                 # [s] ... over the run minus this at its start and end
  worst_goals_listed: 5             # reached goals with the largest true error, listed in soak.json
