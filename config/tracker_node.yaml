# rcm_tracker node: lumped-error particle filter on the stereo endoscope images. Units in brackets.
rcm_tracker:
  ros__parameters:
    arm: psm_classic                  # config/arm/<arm>.yaml
    tool: lnd_400006                  # config/tool/<tool>.yaml
    camera_config: camera             # config/<camera_config>.yaml: intrinsics, calibrated hand-eye
    tracker_config: tracker           # config/<tracker_config>.yaml: defaults of the parameters <group>.<key>
    seed: 1                           # [-] seed of the filter's random generator
    sync_slop_s: 0.005                # [s] left/right images closer than this form a stereo pair
    joint_state_timeout_s: 0.1        # [s] an image needs a measured_js stamped this close to it
    joint_state_buffer: 100           # [messages] measured_js kept to match image stamps (1 s at 100 Hz)
    camera_info_tolerance_px: 0.5     # [px] camera_info K and P must match camera_config this well
    # topics
    left_image_topic: /endoscope/left/image_raw
    right_image_topic: /endoscope/right/image_raw
    measured_js_topic: /PSM1/measured_js
    jaw_measured_js_topic: /PSM1/jaw/measured_js
    lumped_error_topic: /rcm_tracker/lumped_error              # out: TransformStamped b- -> b+
    in_view_correction_topic: /rcm_tracker/in_view_correction  # out: JointState wrist_pitch, wrist_yaw, jaw
    tool_pose_topic: /rcm_tracker/tool_pose                    # out: PoseStamped, camera frame
    diagnostics_topic: /diagnostics
    # frame ids of the lumped transform: header.frame_id = b-, child_frame_id = b+
    base_minus_frame_id: PSM1_base_calibrated
    base_plus_frame_id: PSM1_base_lumped
