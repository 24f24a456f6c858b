# Lumped-error tool tracker (rcm_control.tracking.tracker.LumpedErrorTracker, Richter et al. 2021).
# Load with rcm_control.tracking.config.TrackerConfig.from_yaml(); the tracker node reads the same
# section. Pixel values refer to the full-resolution rectified images of config/camera.yaml.
rcm_tracker:
  ros__parameters:
    # --- marker detection: HSV threshold (OpenCV hue 0-180) + opening + contour centroids
    marker_hsv_lower: [90, 90, 60]       # [H, S, V] lower bound of the blue paint
    marker_hsv_upper: [130, 255, 255]    # [H, S, V] upper bound
    marker_open_kernel: 3                # [px] side of the morphological opening kernel (odd)
    marker_min_area: 6.0                 # [px^2] smallest accepted blob
    marker_max_area: 1500.0              # [px^2] largest accepted blob
    marker_window_margin: 60.0           # [px] while tracking, markers are searched only this far around the predicted model markers (the whole image when lost)
    # --- shaft edges: blur + Otsu mask + Canny + Hough
    line_downscale: 2                    # [-] lines are detected on an image downscaled by this
    line_blur_kernel: 5                  # [px] Gaussian blur kernel (odd), downscaled pixels
    line_canny_low: 40.0                 # [-] Canny hysteresis thresholds on the blurred gray image
    line_canny_high: 120.0               # [-]
    line_mask_dilate: 5                  # [px] (downscaled) dilation of the dark-region (Otsu) mask
    line_hough_rho: 1.0                  # [px] (downscaled) Hough accumulator resolution in rho
    line_hough_theta: 0.0087             # [rad] Hough accumulator resolution in theta (0.5 deg)
    line_hough_threshold: 40             # [votes] minimal accumulator count
    line_max_count: 4                    # [-] most lines kept per image (strongest first)
    line_merge_rho: 10.0                 # [px] lines closer than this in rho ...
    line_merge_theta: 0.1                # [rad] ... and theta are one line
    line_window_margin: 40.0             # [px] while tracking, lines are searched only this far around the predicted shaft (beyond its radius; the whole image when lost)
    line_theta_window: 0.3               # [rad] while tracking, Hough searches this far around the predicted angles
    # --- jaw silhouettes (an addition to Richter's features, rcm_control/tracking/silhouette.py):
    # the metal mask's boundary in a window around the predicted jaws; separates the wrist yaw
    # from the jaw opening, which the one visible jaw marker cannot
    use_silhouette: true                 # [-] add the jaw-silhouette likelihood
    silhouette_refine: false             # [-] true: the sensor-reset Gauss-Newton fit also pulls each jaw-outline point along its normal onto the metalness's nearest metal-to-background crossing (weighted as in the likelihood); off by default (measured against the defaults: docs/tracker, "outline reset fit")
    silhouette_search_step: 0.5          # [px] the outline fit searches each outline point's normal for the metal-to-background crossing at this step (within +-silhouette_max_distance)
    # metal = a continuous metalness >= 1/2 (midpoints of the two ramps). The chroma, unlike the
    # saturation (chroma / value), is not magnified on the dark rim of a shaded jaw, where JPEG's
    # 4:2:0 subsampling bleeds tissue chroma into it (docs/tracker, "Jaw silhouettes on JPEG images")
    metal_chroma_ramp: [5.0, 90.0]       # [0-255] chroma max-min(B, G, R): metalness 1 at or below the first, 0 at or above the second (steel ~7, tissue ~95)
    metal_value_ramp: [30.0, 66.0]       # [0-255] value max(B, G, R): metalness 0 at or below the first, 1 at or above the second (the dark shaft is no metal)
    silhouette_open_kernel: 3            # [px] side of the opening kernel of the metal mask (odd)
    silhouette_fractions: [0.4, 0.6, 0.8, 1.0]  # [-] contour samples along each jaw (fractions of its length; 1 = the corners of its tip)
    silhouette_gamma: 2.0                # [1/px] likelihood -gamma * mean truncated boundary distance, per eye
    silhouette_max_distance: 6.0         # [px] boundary distances are truncated here
    silhouette_covered_distance: 0.5     # [px] score of an outline point inside the image of another part (the other jaw, the wrist)
    silhouette_window_margin: 30.0       # [px] the mask is computed this far around the predicted jaws
    # --- likelihood (Richter sum form, Hungarian association with gating, both cameras)
    point_gamma: 0.3                     # [1/px] gamma of exp(-gamma * distance)
    point_gate: 15.0                     # [px] tau: pairs at or beyond this distance are unmatched
    marker_min_cos: 0.25                 # [-] a model marker is expected when cos(normal, view) > this
    fit_marker_min_cos: 0.05             # [-] the same in the Gauss-Newton fits (reset fit, output filter, initialisation), where an expected marker that is not seen costs nothing: lower, a marker turning into view is matched while the estimate still has it facing away
    image_margin: 2.0                    # [px] expected markers must project this far inside the image
    # Two discs that touch in the image are one blob to the detector, its centroid up to a disc
    # radius from either marker (measured: 4.3-4.5 px residuals at the bench's start, the roll_2
    # and pitch_1 front markers). The model then expects one marker at their area-weighted centroid.
    merge_touching_markers: true         # [-] false: every marker expected on its own (the particles alone did worse with it: orientation median on bench seeds 1-7 0.44-1.00 deg against 0.55-0.68; with the output filter it is part of the default, docs/tracker "Output filter")
    # A disc partly covered by another part is a sliver whose centroid lies off its centre (1.3-1.5
    # px for the yaw_2 jaw marker at the bench's 0.93-1.0 s, blob area 6-10 of 24 px^2)
    hide_partly_covered_markers: true    # [-] true: a marker is hidden when its centre or any of 4 rim points (marker_radius from it in the disc's plane) is hidden; false: its centre only
    marker_radius: 0.0008                # [m] radius of the painted discs (the tracker's tool model; the renderer draws config/camera.yaml's)
    marker_merge_margin: 0.5             # [px] two discs' image ellipses closer than this along the line between them merge (0: touching; over the bench sequence, noise-free, detections >1.5 px from every expected marker: 13 unmerged, 8 at 0, 4 at 0.5, 9 at 0.75)
    use_lines: true                      # [-] add the shaft-line likelihood
    line_gamma_rho: 0.05                 # [1/px] gamma_rho
    line_gamma_theta: 7.5                # [1/rad] gamma_theta
    line_gate_rho: 30.0                  # [px] rho_th of the gate gamma_rho*rho_th + gamma_theta*theta_th
    line_gate_theta: 0.3                 # [rad] theta_th
    log_likelihood_scale: 2.0            # [-] exponent on the likelihood (1 = Richter's form)
    # --- particle filter
    num_particles: 300                   # [-]
    resample_threshold: 0.5              # [-] resample when N_eff < this * N
    init_sigma_translation: 0.001        # [m] initial spread of the lumped transform (link n_b frame)
    init_sigma_rotation: 0.01            # [rad]
    init_sigma_joint: 0.02               # [rad] initial spread of the wrist corrections
    init_sigma_jaw: 0.02                 # [rad] initial spread of the jaw correction
    sigma_translation_rate: 0.0004       # [m/sqrt(s)] random walk of the lumped transform
    sigma_rotation_rate: 0.002           # [rad/sqrt(s)]
    sigma_joint_rate: 0.01               # [rad/sqrt(s)] random walk of the wrist corrections
    sigma_jaw_rate: 0.01                 # [rad/sqrt(s)] random walk of the jaw correction
    joint_noise_factor: 0.01             # [-] Richter: sigma_j = factor * |dq_j| for out-of-view joints
    # Extra random walk per unit of out-of-view joint motion |dq_j| (yaw, pitch, insertion, roll).
    # With constant reading errors E still drifts as the arm moves, because the true and the read
    # chains turn about differently placed axes: measured on the bench sequence (errors 27 deg /
    # 9 cm / 45 deg) ~1.6 mrad and ~0.2 mm per frame, i.e. ~0.5 rad per rad of yaw/pitch, a
    # rotation about the RCM. Rotation noise is applied about the base origin, translation noise
    # in the link-n_b frame (insertion with a pitch error moves the tool off the read axis by
    # ~2 sin(13 deg) ~ 0.45 m/m; 0.7 tracked the depth better on the bench); roll motion leaves
    # E unchanged. These gains are tuned for errors of this size: scale them with the errors.
    motion_translation_gain: [0.03, 0.03, 0.7, 0.0]  # [m/rad, m/rad, m/m, m/rad]
    motion_rotation_gain: [0.5, 0.5, 0.0, 0.0]       # [rad/rad, rad/rad, rad/m, rad/rad]
    motion_rotation_about_base: true     # [-] false: the rotation noise is a body perturbation of link n_b
    # Sensor resetting (an addition to Richter's filter): each frame the lightest share of the
    # particles is redrawn around a Gauss-Newton fit of the features started at the mean.
    reset_fraction: 0.1                  # [-] share of particles redrawn (0 = off)
    reset_iterations: 1                  # [-] Gauss-Newton steps of that fit
    reset_sigma_translation: 0.0003      # [m] spread of the redrawn particles (link n_b frame)
    reset_sigma_rotation: 0.003          # [rad]
    reset_sigma_joint: 0.003             # [rad] spread of their corrections
    explore_window: 1.5                  # [s] for this long after each (re-)initialisation ...
    explore_fraction: 0.5                # [-] ... this share of the redrawn particles ...
    explore_sigma_joint: 0.05            # [rad] ... get their corrections spread this wide (the correction prior's width), for the silhouettes to pick; 0 = off
    # Output filter (an addition to Richter's filter): an iterated Kalman filter on the state
    # (link-n_b twist, corrections) runs beside the particles. Its update is the reset fit's
    # Gauss-Newton (markers, shaft lines, jaw-outline offsets) with the predicted state as a
    # prior; it predicts with the particles' drift and random walk. It takes a newly seen
    # feature in at once, where the particles need 2-8 frames. Its state is the estimate while
    # the particles' mean lies within output_filter_gate of it; else it restarts from that mean.
    # Its start-up bias (docs/tracker, "What held the output filter back at the start") is
    # handled by merge_touching_markers, hide_partly_covered_markers, fit_marker_min_cos and
    # output_filter_walk_scale. With them (the defaults since session 9) bench seeds 1-7:
    # orientation 0.27-0.59 deg, converged in orientation within 1 s on 5 of 7; 33.2 Hz where
    # the particles alone ran 55.0 Hz. output_filter: false gives the particles' mean.
    output_filter: true                  # [-] true: the filter's state is the estimate; false: the particles' weighted mean (figures of both in docs/tracker, "Output filter")
    output_filter_iterations: 3          # [-] Gauss-Newton steps per update
    output_filter_sigma_translation: 0.003  # [m] initial std of the link-n_b position (at each (re)start; 0.001 left a 6 mm initial error 3 mm off for 0.9 s on seed 6, 0.005: seed 3 converged in orientation after 1.63 s)
    output_filter_sigma_rotation: 0.1    # [rad] initial std of its rotation (the roll about the shaft is what the first frames hardly show)
    output_filter_pixel_sigma: 1.0       # [px] std of a marker coordinate in the update (the lines and outlines weigh relative to it as in the likelihood)
    output_filter_outline_sigma: 2.4     # [px] std of a jaw-outline point's offset to the metal boundary in the update (2.4 = the likelihood's weight point_gamma * 16 points / silhouette_gamma; 1.0 converged later on seeds 1-7, 1.23-1.93 s)
    output_filter_huber: 1.0             # [px] Huber threshold of the update's residuals (3.0: start-ups did not converge within 2.5 s on 5 of 7 seeds)
    output_filter_gate: 30.0             # [-] squared Mahalanobis distance of the particles' mean (filter + particle covariance) beyond which the filter restarts from it
    output_filter_walk_scale: 8.0        # [-] the filter's random walk of the lumped transform is this times the particles' while the drift model predicts nothing (its first ~1 s: the bench's E drifts 0.1 deg and 0.25 mm per frame then, the particles' walk is 0.05 deg; bench starts within 1 s, seeds 1-7: 1 = 2 of 7, 6 = 5, 8 = 5, 12 = 5; position converged after up to 0.83 s at 6, 1.00 s at 8)
    output_filter_cover_margin: 1.0      # [px] in its fit an outline point is covered by another part only this far inside it (an emerging jaw is seen a frame earlier)
    # Drift model (an addition to Richter's filter, rcm_control/tracking/drift.py): E(q) =
    # H A(q + e) A(q)^-1 with constant hand-eye error H and out-of-view joint errors e. H and e are
    # fitted (robust Gauss-Newton, prior on e) to a sliding window of the tracker's confident
    # link-n_b estimates; every particle then moves by the predicted increment of E, and the
    # motion noise gains above are scaled by posterior/prior std of e (down to the floor).
    drift_model: true                    # [-] false = Richter's random walk only
    drift_prior_sigma: [0.0, 0.5, 0.1, 0.8]  # [rad, rad, m, rad] yaw, pitch, insertion, roll; 0 = not estimated (a yaw error is a constant factor of H)
    drift_sample_period: 0.1             # [s] shortest time between two samples
    drift_window: 30.0                   # [s] samples older than this are dropped
    drift_refit_period: 0.5              # [s] time between two fits
    drift_iterations: 3                  # [-] Gauss-Newton steps per fit
    drift_min_samples: 10                # [-] fewer samples = no prediction
    drift_sigma_translation: 0.0005      # [m] std of a sample's link-n_b position
    drift_sigma_rotation: 0.01           # [rad] std of a sample's link-n_b orientation
    drift_huber: 3.0                     # [-] Huber threshold of the whitened residuals (per sample)
    drift_noise_floor: 0.0               # [-] smallest scale of the motion noise gains
    max_dt: 0.5                          # [s] longer gaps are treated as this for the random walk
    # --- initialisation from the markers (stereo triangulation + RANSAC + Gauss-Newton)
    init_from_markers: true              # [-] false = start from the calibrated hand-eye only
    stereo_row_tolerance: 4.0            # [px] rectified left/right blobs match within this row gap
    min_depth: 0.03                      # [m] triangulated markers outside [min, max] depth are dropped
    max_depth: 0.3                       # [m]
    init_distance_tolerance: 0.003       # [m] triangle side lengths must agree within this
    init_min_side: 0.0025                # [m] shortest side of a usable triangle
    init_max_hypotheses: 400             # [-] most pose hypotheses scored
    init_roll_steps: 72                  # [-] shaft hypotheses: roll samples about the axis (5 deg)
    init_shift_step: 0.001               # [m] shaft hypotheses: axial step ...
    init_shift_count: 12                 # [-] ... this many each side of the markers' centroid
    init_coarse_candidates: 30           # [-] the best-scoring distinct hypotheses get a short Gauss-Newton refinement ...
    init_coarse_iterations: 3            # [-] ... of this many steps (gate point_gate -> refine_gate) ...
    init_final_candidates: 5             # [-] ... and the best of those after it the full refine_iterations
    init_distinct_translation: 0.003     # [m] two hypotheses whose link-n_b poses are closer than this ...
    init_distinct_rotation: 0.35         # [rad] ... and this (20 deg) are not distinct: only the better one is refined
    refine_iterations: 15                # [-] Gauss-Newton steps on the reprojection error
    refine_gate: 6.0                     # [px] association gate of the refinement
    refine_huber: 1.0                    # [px] Huber threshold of its residuals (robust to outliers)
    correction_prior_sigma: 0.05         # [rad] refinement prior: in-view corrections ~ N(0, this^2)
    # --- lost / re-initialisation
    min_features: 4                      # [-] fewer detected markers + lines (both images) = lost
    min_confidence: 0.5                  # [-] matched share of the expected features below this = lost
    reinit_confidence: 0.8               # [-] below this the tracker tries a marker re-initialisation; an initialisation prefers candidates explaining at least this share of their expected features
    reinit_after: 2.0                    # [s] ... after this long, and at most this often (a try costs ~0.4 s)
    reinit_margin: 0.5                   # [-] log-likelihood gain a re-initialisation must bring

# Synthetic evaluation of rcm-tracker-bench (rcm_control.tracking.bench). The trajectory is on the
# TRUE joints (q_true = centre + amplitude sin(2 pi t / period + phase)); the readings are
# q_read = q_true - e, so the tool stays in view whatever the reading errors.
rcm_tracker_bench:
  ros__parameters:
    duration: 20.0                     # [s] sequence length
    rate: 30.0                         # [Hz] stereo frame rate
    seed: 1                            # [-] seed of the renderer and the tracker
    q_center: [0.0, 0.0, 0.135, 0.0, 0.0, 0.0]        # [rad, rad, m, rad, rad, rad] true joints
    q_amplitude: [0.10, 0.08, 0.015, 0.9, 0.45, 0.45]  # [rad or m]
    q_period: [11.0, 8.0, 13.0, 9.0, 5.0, 6.0]        # [s]
    q_phase: [0.0, 1.0, 2.0, 0.5, 1.5, 2.5]           # [rad]
    jaw_center: 0.35                   # [rad] true jaw
    jaw_amplitude: 0.25                # [rad]
    jaw_period: 4.0                    # [s]
    e_max: [0.0, 0.925025, 0.1835, 1.5707963]   # [rad, rad, m, rad] paper's e_max (53 deg, 0.1835 m, 90 deg)
    error_fraction: 0.5                # [-] out-of-view reading error = fraction * e_max
    in_view_error: [0.06, -0.05]       # [rad] wrist pitch, wrist yaw reading errors (3.4, -2.9 deg)
    jaw_error: 0.05                    # [rad] jaw reading error
    detection_noise_px: 1.0            # [px] std of the marker shift in the rendered images
    occlusion_start: 10.0              # [s] start of the total occlusion
    occlusion_duration: 1.0            # [s]
    converged_position: 0.002          # [m] "converged": tip error below this ...
    converged_orientation: 0.0349      # [rad] ... and orientation error below this (2 deg) ...
    converged_hold: 0.5                # [s] ... for this long
    overlay_time: 6.0                  # [s] frame drawn in the PNG overlay (the last one if the sequence is shorter)
    start_time: 0.0                    # [s] the sequence starts at this time of the trajectory
    startup_starts: [0.0, 2.0, 4.0, 6.0, 8.0, 10.0, 12.0, 14.0, 16.0, 18.0]  # [s] --startup-sweep: cold starts at these trajectory times (run k uses seed + k) ...
    startup_duration: 3.5              # [s] ... each this long, without occlusion
    startup_target: 1.0                # [s] the sweep counts the starts converged within this
    # Information reference of each sweep start (rcm_control/tracking/observability.py): the RMS
    # tip-orientation error the in-view corrections leave at the MAP estimate, from the Fisher
    # information of the start's features at the true state (markers with detection_noise_px,
    # and these stds; lumped transform known, noise independent across frames: optimistic)
    information_line_rho_px: 0.8       # [px] shaft-line offset std (measured median |error| 0.5-0.8 px)
    information_line_theta_rad: 0.005  # [rad] shaft-line angle std (measured median 0.28 deg)
    information_outline_px: 1.0        # [px] jaw-outline point std normal to the jaw (binary metal mask: pixel-quantised)
    information_fraction: 0.5          # [-] "corrections determined" once the reference is below this share of converged_orientation
    # The tracked reference also keeps the lumped transform's error: a linearised Kalman filter
    # about the truth with the tracker's random walk (sigma_*_rate, motion gains; no drift model)
    information_lumped_sigma: [0.01, 0.05]  # [m, rad] its prior stds of the lumped transform (the hand-eye error's size, 10 mm / 3 deg)
