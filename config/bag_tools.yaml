# Bag tools without ROS (rcm-bag kinematics, rcm-bag convert, rcm-replay --controller on a bag
# without images). Units in brackets.

# rcm-bag kinematics BAG|CSV: the project's forward kinematics against the console's measured_cp,
# through one constant base transform fitted by least squares (Kabsch) over the whole recording.
kinematics_check:
  measured_js: measured_js        # topic under /<arm>/ of the joint readings
  measured_cp: measured_cp        # topic under /<arm>/ of the console's pose of the same readings
  setpoint_js: setpoint_js        # the same check for the setpoints, when the bag has both
  setpoint_cp: setpoint_cp
  match_slop_s: 0.005             # [s] max header-stamp difference of a joint reading and its pose
  min_pairs: 20                   # [-] fewer matched pairs than this is an error
  large_position_m: 0.0005        # [m] median position residual above which the model is called wrong
  large_rotation_rad: 0.01        # [rad] median rotation residual above which the model is called wrong
  # Tracking quality: lag of measured_js behind setpoint_js, searched on a grid
  max_lag_s: 0.2                  # [s] largest lag tried
  lag_step_s: 0.0005              # [s] grid step
  # Candidates tried when the residuals are large (config/arm/<a>.yaml x config/tool/<t>.yaml);
  # an empty list = every shipped file.
  arms: []
  tools: []

# rcm-replay BAG --controller on a bag without images: the controller runs open loop on the
# recorded measured_js with a constant lumped error in place of the tracker.
controller_replay:
  setpoint_js: setpoint_js        # topic under /<arm>/ of the console's setpoints (the goals)
  estimate_rate_hz: 30.0          # [Hz] rate of the constant lumped estimate (as a tracker's)
  # Goals: the console's setpoint_js through the model's FK into the camera frame, one every
  # goal_period_s; without setpoint_js, the pose of the first measured_js is held.
  goal_period_s: 0.1              # [s]
  # Constant lumped error T_b-_b+ (row-major 4x4, [m]); identity = a perfect kinematic chain.
  lumped_error:
    - [1.0, 0.0, 0.0, 0.0]
    - [0.0, 1.0, 0.0, 0.0]
    - [0.0, 0.0, 1.0, 0.0]
    - [0.0, 0.0, 0.0, 1.0]
