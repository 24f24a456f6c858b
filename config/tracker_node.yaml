# rcm_tracker node: lumped-error particle filter on the stereo endoscope images. Units in brackets.
rcm_tracker:
  ros__parameters:
    arm: psm_classic                  # config/arm/<arm>.yaml
    tool: lnd_400006                  # config/tool/<tool>.yaml (checked against the console's tool_type)
    camera_config: camera             # config/<camera_config>.yaml: marker look, fallback intrinsics and hand-eye
    tracker_config: tracker           # config/<tracker_config>.yaml: defaults of the parameters <group>.<key>
    seed: 1                           # [-] seed of the filter's random generator
    # --- camera input (rcm_control/stereo_input.py): {rig}/{left,right}/{image} and .../camera_info
    rig: /endoscope                   # namespace of the stereo topics (dvrk_video: /<rig>)
    image: image_rect_color           # image topic name; image_raw with rectify: true
    transport: raw                    # raw (sensor_msgs/Image) or compressed ({image}/compressed, jpeg/png)
    image_qos: reliable               # reliable or best_effort (gscam use_sensor_data_qos)
    image_queue_depth: 1              # [messages] per eye: a slow filter drops frames instead of lagging
    rectify: false                    # true: rectify raw images with K, D, R, P of camera_info (OpenCV)
    camera_model: camera_info         # camera_info: fx, fy, cx, cy, baseline from the P matrices; camera_config: P checked against it
    nominal_frame_rate_hz: 30.0       # [Hz] camera frame rate (sets the default sync slop)
    sync_slop_s: 0.0                  # [s] left/right stamps closer than this pair up (0: half a frame period)
    video_latency_s: 0.0              # [s] images show the scene this long before their stamp (readings taken at stamp - latency)
    joint_state_timeout_s: 0.1        # [s] max gap between the two readings around an image time
    # --- frozen camera (rcm_control/frozen_camera.py): an eye's image unchanged while the joints move
    frozen_camera_thumbnail_px: 64    # [px] the images are compared as 64 x 64 grey thumbnails
    frozen_camera_tolerance: 0.5      # [grey levels] largest thumbnail change counted as the same image
    # [rad, rad, m, rad, rad, rad] joint motion since the image last changed that makes it frozen
    frozen_camera_min_motion: [0.02, 0.02, 0.002, 0.05, 0.05, 0.05]
    joint_state_buffer: 100           # [messages] readings kept to match image stamps (1 s at 100 Hz)
    camera_info_tolerance_px: 0.5     # [px] camera_config mode: camera_info P must match camera_config this well
    stereo_tolerance_px: 0.5          # [px] left and right P must share fx, fy, cx, cy within this
    min_baseline_m: 0.001             # [m] smallest plausible stereo baseline (dVRK endoscopes: ~4-6 mm)
    max_baseline_m: 0.02              # [m] largest plausible stereo baseline
    # --- hand-eye T_c_bminus (rcm_control/registration.py)
    registration_file: none           # dvrk_camera_registration JSON; none = camera_config's calibrated hand-eye
    registration_format: detect       # opencv, dvrk, suj; detect = from content and file name (never guessed)
    # suj-fixed.json entry only: the ECM's local/measured_cp when the registration was made, 16 numbers
    # row-major [m] (translation in the last column); all zero = not given, and a suj file is refused
    registration_ecm_local_cp: [0.0, 0.0, 0.0, 0.0,
                                0.0, 0.0, 0.0, 0.0,
                                0.0, 0.0, 0.0, 0.0,
                                0.0, 0.0, 0.0, 0.0]
    live_base_frame: false            # true: T_c_bminus = F * measured_cp * inverse(local/measured_cp) (console base-frame = camera, dVRK convention)
    live_base_tolerance_m: 0.001      # [m] live base: rebuild the tracker when the hand-eye moves more than this
    live_base_tolerance_rad: 0.01     # [rad] or turns more than this
    # --- confidence (rcm_control/tracking/confidence.py)
    converged_position_std_m: 0.002   # [m] converged when the particles' position std is below this
    converged_rotation_std_rad: 0.03  # [rad] and their rotation std below this
    # topics
    measured_js_topic: /PSM1/measured_js
    jaw_measured_js_topic: /PSM1/jaw/measured_js
    tool_type_topic: /PSM1/tool_type
    tool_type_wait_s: 2.0             # [s] no output until the console's tool_type arrives, or this long after start-up
    measured_cp_topic: /PSM1/measured_cp
    local_measured_cp_topic: /PSM1/local/measured_cp
    lumped_error_topic: /rcm_tracker/lumped_error              # out: TransformStamped b- -> b+
    lumped_error_covariance_topic: /rcm_tracker/lumped_error_covariance  # out: PoseWithCovarianceStamped
    in_view_correction_topic: /rcm_tracker/in_view_correction  # out: JointState wrist_pitch, wrist_yaw, jaw
    tool_pose_topic: /rcm_tracker/tool_pose                    # out: PoseStamped, camera frame
    diagnostics_topic: /diagnostics
    # frame ids of the lumped transform: header.frame_id = b-, child_frame_id = b+
    base_minus_frame_id: PSM1_base_calibrated
    base_plus_frame_id: PSM1_base_lumped
