# Synthetic dVRK-like stereo endoscope: rectified pinhole pair, hand-eye, and the renderer's look.
# Frames: the camera frame is the LEFT camera optical frame (z forward, x right, y down); the right
# camera sits at +baseline along x. "b" is the PSM base (RCM, link0); "b-" is the base where the
# calibrated hand-eye puts it. Load with rcm_control.camera.StereoCamera.from_config(),
# load_hand_eye() and rcm_control.tracking.render.RenderConfig.from_yaml().
rcm_endoscope:
  ros__parameters:
    # --- rectified stereo pair (both eyes share K after rectification)
    width: 640                # [px] image width per eye
    height: 512               # [px] image height per eye
    fx: 880.0                 # [px] focal length (dVRK Classic endoscope calibrations: ~800-1000 px)
    fy: 880.0                 # [px]
    cx: 320.0                 # [px] principal point
    cy: 256.0                 # [px]
    baseline: 0.0055          # [m] distance between the two optical centres (dVRK: ~5 mm)
    left_frame_id: "endoscope_left_optical"    # frame ids for CameraInfo / images
    right_frame_id: "endoscope_right_optical"
    # --- true hand-eye T_c_b: the camera looks from eye_in_base at target_in_base (PSM base frame);
    # image "up" is the projection of up_in_base.
    eye_in_base: [0.07, 0.02, -0.02]         # [m] left optical centre in the PSM base frame
    target_in_base: [0.0, 0.0, -0.125]       # [m] point on the optical axis
    up_in_base: [0.0, 0.0, 1.0]              # [-] direction shown towards the top of the image
    # --- calibrated hand-eye T_c_bminus = T_c_b T_b_bminus, T_b_bminus = exp([t; w]) in the base frame
    hand_eye_error_translation: [0.006, -0.008, 0.0]   # [m] t of T_b_bminus (norm 10 mm)
    hand_eye_error_rotation: [0.0, 0.03, 0.0429]       # [rad] axis-angle w of T_b_bminus (norm 3 deg)
    # --- renderer (rcm_control.tracking.render)
    background_seed: 7        # [-] seed of the precomputed tissue texture (fixed scene)
    background_depth: 0.14    # [m] depth of the tissue plane (sets the background's stereo disparity)
    tissue_bgr: [95.0, 105.0, 190.0]       # [0-255] mean tissue colour (pinkish red), BGR
    tissue_contrast: 35.0     # [0-255] amplitude of the low-frequency tissue texture
    vessel_count: 14          # [-] dark vessels drawn on the tissue
    vignetting: 0.35          # [-] brightness loss at the image corners (0 = none)
    lighting_variation: 0.12  # [-] half-range of the per-frame global light gain (uniform)
    sensor_noise: 4.0         # [0-255] std of the additive Gaussian sensor noise
    noise_bank_size: 6        # [-] precomputed noise frames the renderer draws from
    shaft_bgr: [38.0, 38.0, 42.0]          # [0-255] shaft colour (black plastic), BGR
    metal_bgr: [165.0, 168.0, 172.0]       # [0-255] wrist and jaw colour (steel), BGR
    marker_bgr: [215.0, 110.0, 20.0]       # [0-255] painted marker colour (blue), BGR
    # marker discs (the tool's paint; the tracker's model reads them too: rcm_control.camera.MarkerGeometry)
    marker_radius: 0.0008     # [m] radius of the painted discs
    marker_min_cos: 0.25      # [-] a disc is seen when cos(normal, ray to the eye) exceeds this
    marker_jitter_px: 0.0     # [px] std of a random shift of each drawn marker (detection noise)
    shading_strips: 8         # [-] strips used to shade the shaft cylinder
    ambient: 0.35             # [-] ambient share of the headlight shading
    near_clip: 0.01           # [m] geometry closer than this to the camera is clipped
    blur_sigma: 0.0           # [px] Gaussian blur of the whole frame (0 = off)
    occluder_count: 0         # [-] random tissue-coloured blobs drawn over the tool (0 = off)
    occluder_radius: 40.0     # [px] radius of those blobs
