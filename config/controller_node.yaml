# rcm_controller node: one controller behind the safety supervisor, stepped on each measured_js (or at a
# fixed rate), streaming servo_jv or servo_jp. Units in brackets.
rcm_controller:
  ros__parameters:
    arm: psm_classic                  # config/arm/<arm>.yaml
    tool: lnd_400006                  # config/tool/<tool>.yaml
    camera_config: camera             # config/<camera_config>.yaml: calibrated hand-eye T_c_bminus
    controllers_config: controllers   # config/<controllers_config>.yaml: solver settings of each law
    controller: rr                    # rr (bilevel, default) | rr_out_of_view | ik | baseline
    rate_hz: 200.0                    # [Hz] mode timer: the control rate; both modes: the nominal step dt =
                                      #   1 / rate_hz (joint-limit guard horizon, jaw ramp step, gain per step)
    mode: event                       # event: step on each measured_js (timer = watchdog) | timer: step at rate_hz
    watchdog_timeout_s: 0.02          # [s] mode event: the timer (every half of this) steps, giving the zero
                                      #   command of stale inputs, when no measured_js came for this long
                                      #   (2 periods at 100 Hz)
    output: servo_jv                  # servo_jv: velocity command (mock PSM, servo_jv_bridge) | servo_jp: position
                                      #   integrated from the command + velocity, as the dVRK console takes it
                                      #   (integrator settings: config/servo_jv_bridge.yaml)
    gain_per_s: 4.0                   # [1/s] error decay rate; per tick alpha = gain_per_s / rate_hz
    camera_frame_id: /endoscope/left_frame    # the only frame goals may be given in (the left camera_info frame_id)
    # topics
    measured_js_topic: /PSM1/measured_js
    jaw_measured_js_topic: /PSM1/jaw/measured_js
    lumped_error_topic: /rcm_tracker/lumped_error            # geometry_msgs/TransformStamped
    in_view_correction_topic: /rcm_tracker/in_view_correction  # sensor_msgs/JointState
    goal_topic: /rcm_controller/goal                  # in: geometry_msgs/PoseStamped (camera frame)
    jaw_goal_topic: /rcm_controller/jaw_goal          # in: sensor_msgs/JointState, name jaw [rad]
    tool_type_topic: /PSM1/tool_type                  # in: std_msgs/String (transient local), tool name
    servo_jv_topic: /PSM1/servo_jv                    # out (output servo_jv): sensor_msgs/JointState velocity
    servo_jp_topic: /PSM1/servo_jp                    # out (output servo_jp): position + velocity [rad, m, /s]
    setpoint_js_topic: /PSM1/setpoint_js              # in (output servo_jp): the console's PID set point
    covariance_topic: /rcm_tracker/lumped_error_covariance  # in: geometry_msgs/PoseWithCovarianceStamped
    jaw_servo_jp_topic: /PSM1/jaw/servo_jp            # out: jaw position in reading coordinates
    status_topic: /rcm_controller/status              # out: std_msgs/String (status: reason)
    goal_reached_topic: /rcm_controller/goal_reached  # out: std_msgs/Bool
    error_topic: /rcm_controller/error                # out: std_msgs/Float64MultiArray [m, rad]
    diagnostics_topic: /diagnostics                   # out: diagnostic_msgs/DiagnosticArray
    diagnostics_period_s: 0.5                         # [s]
    status_period_s: 0.02                             # [s] status, goal_reached, error: 50 Hz and on change
    # the console's arm state (CRTK): motion only while ENABLED, homed and not busy
    operating_state_topic: /PSM1/operating_state      # in: crtk_msgs/OperatingState (transient_local)
    arm_error_topic: /PSM1/error                      # in: std_msgs/String; any error stops motion
    state_command_topic: /PSM1/state_command          # out: crtk_msgs/StringStamped
    require_operating_state: true     # no motion until an operating_state arrives (false: consoles and
                                      #   bags that publish none; the arm is then assumed ready)
    enable_on_start: false            # true: send enable + home at start-up, as dVRK Python clients do
    enable_timeout_s: 30.0            # [s] log an error if the arm is not ready this long after enable+home
    # supervisor (rcm_control/supervisor.py)
    joint_state_timeout_s: 0.1        # [s] measured_js older than this stops the arm (10 periods at 100 Hz)
    tracker_timeout_s: 0.6            # [s] tracker estimate older than this stops the arm (9 frames at 15 Hz;
                                      #     a marker re-initialisation of the tracker takes ~0.4 s)
    goal_tolerance_m: 0.0005          # [m] goal reached below this estimated position error
    goal_tolerance_rad: 0.0087        # [rad] and below this orientation error (0.5 deg)
    divergence_margin_m: 0.01         # [m] error 10 mm above its best since the goal ...
    divergence_cycles: 200            # [-] ... for 200 cycles (1 s at 200 Hz) stops motion
    workspace_margin_m: 0.005         # [m] reach tolerance of the goal workspace check
    goal_estimate_motion_m: 0.0005    # [m] goal_reached withheld while the tool tip moved more than this
                                      #     since the image of the newest estimate (the lumped error moves
                                      #     with the arm: the estimate holds at the pose it was seen at)
    # tracker confidence gate (rcm_control.supervisor.ConfidenceGate): stds = sqrt of the largest eigenvalue
    # of the covariance's position / rotation block
    confidence_reached_pos_std_m: 0.002     # [m] goal_reached withheld while the position std is above this
    confidence_reached_rot_std_rad: 0.03    # [rad] ... or the rotation std above this (1.7 deg)
    confidence_hold_pos_std_m: 0.01         # [m] zero command while the position std is above this
    confidence_hold_rot_std_rad: 0.1        # [rad] ... or the rotation std above this (5.7 deg)
    confidence_timeout_s: 0.6               # [s] an older covariance (after one came) withholds goal_reached
    confidence_before_covariance: report    # before any covariance: report (goal_reached as without the gate:
                                            #   trackers and bags that publish none) | withhold | hold
    # plausibility gate (rcm_control/plausibility.py): a refused input holds the arm until a new goal
    reading_speed_margin: 2.0       # [-] a reading may move 2 x the fastest command of the last ...
    command_window_s: 0.2           # [s] ... 0.2 s (the arm's lag behind its command) x the stamp difference ...
    reading_slack_rad: 0.005        # [rad] ... plus this (revolute joints; 0.3 deg of encoder noise)
    reading_slack_m: 0.0005         # [m] ... plus this (insertion)
    estimate_jump_m: 0.02           # [m] the lumped error's translation may change 20 mm per estimate ... (a tracker
                                    #   re-converging after a loss moves it ~10 mm; a wild one 5 cm)
    estimate_speed_m_per_s: 0.02    # [m/s] ... plus 20 mm/s x the stamp difference (tracker noise is ~0.2 mm)
    estimate_jump_rad: 0.2          # [rad] its rotation 11 deg per estimate ... (a wild one 30 deg)
    estimate_speed_rad_per_s: 0.3   # [rad/s] ... plus 17 deg/s x the stamp difference
    future_stamp_tolerance_s: 0.05  # [s] inputs stamped further ahead of this host's clock stop the arm
