# mock_psm node: a simulated dVRK PSM with hidden joint-reading errors and a synthetic stereo
# endoscope, on the dVRK CRTK topics. Units in brackets.
mock_psm:
  ros__parameters:
    arm: psm_classic                  # config/arm/<arm>.yaml
    tool: lnd_400006                  # config/tool/<tool>.yaml
    camera_config: camera             # config/<camera_config>.yaml: cameras, true + calibrated hand-eye, look
    seed: 3                           # [-] seed of the renderer's noise
    joint_rate_hz: 100.0              # [Hz] measured_js etc. (dVRK default 100 Hz; up to 1000)
    camera_rate_hz: 30.0              # [Hz] stereo images (0 disables the camera)
    render_process: true              # render in a separate process (false: in the node's own)
    render_wait_s: 0.025              # [s] the camera timer waits this long for a frame, else
                                      #     publishes it at its next tick (newest pose wins)
    publish_compressed: false         # also JPEG on <image topic>/compressed (image_transport)
    jpeg_quality: 90                  # [-] JPEG quality (1-100) of the compressed images
    # hidden state (rcm_control/mock_psm.py)
    initial_q: [0.0, 0.0, 0.12, 0.0, 0.0, 0.0]   # [rad, rad, m, rad, rad, rad] initial readings
    initial_jaw: 0.35                 # [rad] initial jaw reading
    # e = q_true - q_read: out-of-view yaw, pitch [rad], insertion [m], roll [rad], in-view wrist [rad]
    reading_error: [0.0, 0.0873, 0.008, 0.2618, 0.0524, -0.0349]   # 0, 5 deg, 8 mm, 15 deg, 3 deg, -2 deg
    jaw_reading_error: 0.0349         # [rad] 2 deg
    command_timeout_s: 0.05           # [s] servo_jv older than this stops the arm
    max_step_s: 0.02                  # [s] a longer physics step (process stopped) moves the arm by this only
    # topics (dVRK >= 2.3 CRTK names under the arm namespace)
    measured_js_topic: /PSM1/measured_js
    setpoint_js_topic: /PSM1/setpoint_js
    jaw_measured_js_topic: /PSM1/jaw/measured_js
    measured_cp_topic: /PSM1/measured_cp
    local_measured_cp_topic: /PSM1/local/measured_cp
    servo_jv_topic: /PSM1/servo_jv
    servo_jp_topic: /PSM1/servo_jp
    jaw_servo_jp_topic: /PSM1/jaw/servo_jp
    command_queue_depth: 10           # [-] servo/jaw subscriptions (stale commands are dropped by send time)
    # the console's arm state (CRTK): DISABLED until `enable` + `home` on state_command, as a real arm
    state_command_topic: /PSM1/state_command
    operating_state_topic: /PSM1/operating_state
    warning_topic: /PSM1/warning
    error_topic: /PSM1/error
    tool_type_topic: /PSM1/tool_type
    arm_name: PSM1
    setpoint_lag: true                # setpoint_js one publish period behind, as the console's
    console_initial_state: DISABLED   # DISABLED or ENABLED
    console_initial_homed: false
    console_homing_time_s: 1.0        # [s] home keeps the arm busy this long
    # [rad, rad, m, rad, rad, rad] FAULT when a servo_jp asks a joint farther than this from its
    # reading (the console's PID tracking-error check; 0.6 rad at the discs for the PSM)
    console_tracking_error_tolerance: [0.2, 0.2, 0.02, 0.6, 0.6, 0.6]
    console_tool_type: LARGE_NEEDLE_DRIVER:400006
    # measured_js (and setpoint_js) names yaw, pitch, insertion, disc_1..disc_4 until homing ends,
    # as a PSM before its tool is engaged
    console_disc_names_until_homed: false
    base_frame_id: PSM1_base          # frame of measured_cp (base_frame = identity, as the dVRK default)
    local_frame_id: PSM1_local        # frame of local/measured_cp (the RCM)
    stereo_rig: /endoscope            # images on <rig>/{left,right}/<stereo_image> and camera_info,
                                      # frame ids <rig>/left_frame, <rig>/right_frame
    stereo_image: image_rect_color    # rectified rgb8 (dvrk_video's image_proc output)
    # ground truth, for evaluation only (never read by the tracker or controller)
    ground_truth_js_topic: /ground_truth/PSM1/measured_js          # true joints + jaw
    ground_truth_tool_pose_topic: /ground_truth/PSM1/tool_pose     # true tool tip, camera frame
    ground_truth_jaw_tip_topic: /ground_truth/PSM1/jaw_tip_pose    # true jaw tip, camera frame
    # in, for tests and the fault campaign only: std_msgs/Bool, false = the camera sees no tool
    # (it left the view) until true again
    tool_visible_topic: /mock_psm/tool_visible
