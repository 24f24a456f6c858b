# Lumped-error tool tracker (rcm_control.tracking, docs/tracker/README.md). One section per part of the
# tracker; load with rcm_control.tracking.config.TrackerConfig.from_yaml(). The tracker node declares
# them as ROS parameters <group>.<key>. Pixel values refer to the full-resolution rectified images of
# config/camera.yaml, which also holds the marker discs' radius and visibility angle (the tool's paint).
rcm_tracker:
  ros__parameters:
    detection:  # rcm_control/tracking/markers.py, lines.py, silhouette.py
      # markers (markers.py): two-level HSV threshold (OpenCV hue 0-180), highlights bridged,
      # area by coverage, fragments merged, blueness-weighted centroids
      marker_hsv_lower: [95, 90, 60]     # [H, S, V] lower bound of strong paint (a blob needs some)
      marker_hsv_upper: [115, 255, 255]  # [H, S, V] upper bound of all paint (hue > 115: purple fringes of glints)
      marker_weak_lower: [95, 60, 30]    # [H, S, V] lower bound of weak paint (grows the blobs: dim markers)
      marker_open_kernel: 3              # [px] side of the morphological opening kernel (odd)
      marker_highlight_lower: [0, 0, 210]     # [H, S, V] bounds of a specular highlight (pale, bright) ...
      marker_highlight_upper: [180, 90, 255]  # [H, S, V] ... that joins the paint around it
      marker_highlight_reach: 5          # [px] highlights inside the paint's closing by a (2 x this + 1) square join it
      marker_min_area: 6.0               # [px^2] smallest accepted blob (paint counted by coverage)
      marker_max_area: 1500.0            # [px^2] largest accepted blob (weak paint is followed sqrt(this) px)
      marker_fragment_ratio: 0.25        # [-] a blob at most this share of a nearby blob's area ...
      marker_fragment_gap: 0.6           # [-] ... within this many of its equivalent radii is a piece of it
      marker_window_margin: 60.0         # [px] tracking: search this far around the predicted markers
      # shaft edges: blur, Otsu dark-region mask, Canny, Hough (on a downscaled image)
      line_downscale: 2                  # [-] downscale factor of the line image
      line_blur_kernel: 5                # [px] Gaussian blur kernel (odd), downscaled pixels
      line_canny_low: 40.0               # [-] Canny hysteresis thresholds on the blurred gray image
      line_canny_high: 120.0             # [-]
      line_mask_dilate: 5                # [px] dilation of the dark-region mask, downscaled pixels
      line_hough_rho: 1.0                # [px] Hough resolution in rho, downscaled pixels
      line_hough_theta: 0.0087           # [rad] Hough resolution in theta (0.5 deg)
      line_hough_threshold: 40           # [votes] smallest accumulator count
      line_max_count: 4                  # [-] most lines kept per image, strongest first
      line_merge_rho: 10.0               # [px] lines closer than this in rho ...
      line_merge_theta: 0.1              # [rad] ... and in theta are one line
      line_window_margin: 40.0           # [px] tracking: search this far around the predicted shaft
      line_theta_window: 0.3             # [rad] tracking: Hough angles this far around the predicted ones
      # jaw silhouettes: metalness = min(chroma ramp, value ramp), metal where >= 1/2
      metal_chroma_ramp: [5.0, 90.0]     # [0-255] chroma max-min(B,G,R): metalness 1 at/below, 0 at/above
      metal_value_ramp: [30.0, 66.0]     # [0-255] value max(B,G,R): metalness 0 at/below, 1 at/above
      silhouette_open_kernel: 3          # [px] side of the opening kernel of the metal mask (odd)
      silhouette_window_margin: 30.0     # [px] the mask is computed this far around the predicted jaws
      silhouette_max_distance: 6.0       # [px] boundary distances are truncated here
    likelihood:  # rcm_control/tracking/likelihood.py: Richter's sum form, Hungarian association
      point_gamma: 0.3                   # [1/px] gamma of exp(-gamma * distance)
      point_gate: 15.0                   # [px] tau: pairs at or beyond this distance are unmatched
      image_margin: 2.0                  # [px] expected markers project this far inside the image
      marker_merge_margin: 0.5           # [px] two discs' image ellipses this close are one blob
      marker_merge_margin_observed: 2.5  # [px] ... and this close when the frame shows one blob (within
                                         #     point_gate of their merged centroid, no two detections ...
      marker_merge_tolerance: 3.0        # [px] ... offset as the two discs are, within this)
      line_gamma_rho: 0.05               # [1/px] gamma_rho of the shaft lines
      line_gamma_theta: 7.5              # [1/rad] gamma_theta
      line_gate_rho: 30.0                # [px] rho_th of the gate gamma_rho*rho_th + gamma_theta*theta_th
      line_gate_theta: 0.3               # [rad] theta_th
      occlusion_per_state: false         # [-] true: each particle's own marker occlusion test; false: the
                                         #     particles' mean's, once per frame (the fits: their own state's)
      use_silhouette: true               # [-] add the jaw-silhouette term (needs the metal ramps above)
      silhouette_fractions: [0.4, 0.6, 0.8, 1.0]  # [-] outline samples along each jaw (1 = tip corners)
      silhouette_gamma: 2.0              # [1/px] term -gamma * mean truncated boundary distance, per eye
      silhouette_covered_distance: 0.5   # [px] score of an outline point inside another part's image
      log_likelihood_scale: 2.0          # [-] exponent on the likelihood (1 = Richter's form)
    particle_filter:  # rcm_control/tracking/particle_filter.py, motion.py
      num_particles: 300                 # [-]
      resample_threshold: 0.5            # [-] resample when N_eff < this * N
      init_sigma_translation: 0.001      # [m] initial spread of the lumped transform (link-n_b frame)
      init_sigma_rotation: 0.01          # [rad]
      init_sigma_joint: 0.02             # [rad] initial spread of the wrist corrections
      init_sigma_jaw: 0.02               # [rad] initial spread of the jaw correction
      sigma_translation_rate: 0.0004     # [m/sqrt(s)] random walk of the lumped transform
      sigma_rotation_rate: 0.002         # [rad/sqrt(s)]
      sigma_joint_rate: 0.01             # [rad/sqrt(s)] random walk of the wrist corrections
      sigma_jaw_rate: 0.01               # [rad/sqrt(s)] random walk of the jaw correction
      joint_noise_factor: 0.01           # [-] Richter: sigma_j = factor * |dq_j| for out-of-view joints
      # extra walk per unit of out-of-view joint motion |dq_j| (yaw, pitch, insertion, roll): with
      # reading errors the true and read chains turn about different axes, so E moves with the arm;
      # translation in the link-n_b frame, rotation about the base origin (the RCM)
      motion_translation_gain: [0.03, 0.03, 0.7, 0.0]  # [m/rad, m/rad, m/m, m/rad]
      motion_rotation_gain: [0.5, 0.5, 0.0, 0.0]       # [rad/rad, rad/rad, rad/m, rad/rad]
      max_dt: 0.5                        # [s] longer gaps count as this for the random walk
      # sensor resetting: each frame the lightest share is redrawn around a fit started at the mean
      reset_fraction: 0.1                # [-] share of particles redrawn (0 = off)
      reset_iterations: 1                # [-] Gauss-Newton steps of that fit
      reset_sigma_translation: 0.0003    # [m] spread of the redrawn particles (link-n_b frame)
      reset_sigma_rotation: 0.003        # [rad]
      reset_sigma_joint: 0.003           # [rad] spread of their corrections
      explore_window: 1.5                # [s] for this long after each (re-)initialisation ...
      explore_fraction: 0.5              # [-] ... this share of the redrawn particles ...
      explore_sigma_joint: 0.05          # [rad] ... gets its corrections spread this wide (0 = off)
    output_filter:  # rcm_control/tracking/output_filter.py: iterated Kalman filter beside the particles
      enabled: true                      # [-] true: its state is the estimate; false: the particles' mean
      iterations: 3                      # [-] Gauss-Newton steps per update
      sigma_translation: 0.003           # [m] initial std of the link-n_b position, at each (re)start
      sigma_rotation: 0.1                # [rad] initial std of its rotation
      pixel_sigma: 1.0                   # [px] std of a marker coordinate in the update
      outline_sigma: 2.4                 # [px] std of a jaw-outline point's offset to the metal boundary
      huber: 1.0                         # [px] Huber threshold of the update's residuals
      gate: 30.0                         # [-] squared Mahalanobis distance to the particles' mean: restart
      walk_scale: 8.0                    # [-] lumped walk over the particles' while the drift model is idle
      cover_margin: 1.0                  # [px] an outline point is covered only this far inside a part
      search_step: 0.5                   # [px] step of the boundary search along an outline normal
    drift:  # rcm_control/tracking/drift.py: E(q) = H A(q + e) A(q)^-1 fitted to confident estimates
      enabled: true                      # [-] false: Richter's random walk only
      prior_sigma: [0.0, 0.5, 0.1, 0.8]  # [rad, rad, m, rad] yaw, pitch, insertion, roll; 0 = not estimated
      sample_period: 0.1                 # [s] shortest time between two samples
      window: 30.0                       # [s] samples older than this are dropped
      refit_period: 0.5                  # [s] time between two fits
      iterations: 3                      # [-] Gauss-Newton steps per fit
      min_samples: 10                    # [-] fewer samples = no prediction
      sigma_translation: 0.0005          # [m] std of a sample's link-n_b position
      sigma_rotation: 0.01               # [rad] std of a sample's link-n_b orientation
      huber: 3.0                         # [-] Huber threshold of the whitened residuals (per sample)
      noise_floor: 0.0                   # [-] smallest scale of the motion noise gains
    fit:  # rcm_control/tracking/fit.py: robust Gauss-Newton on the stereo reprojection error
      iterations: 15                     # [-] steps of a full refinement (initialisation)
      gate: 6.0                          # [px] association gate (the full refinement shrinks to it)
      huber: 1.0                         # [px] Huber threshold of the residuals
      correction_prior_sigma: 0.05       # [rad] prior: in-view corrections ~ N(reading, this^2)
      marker_min_cos: 0.05               # [-] a marker is expected when cos(normal, view) > this
      relinearise_px: 1.0                # [px] fits keep the last linearisation until they move a feature this far
    initialisation:  # rcm_control/tracking/initialisation.py: hypotheses, short and full refinements
      stereo_row_tolerance: 4.0          # [px] rectified left/right blobs match within this row gap
      min_depth: 0.03                    # [m] triangulated markers outside [min, max] depth are dropped
      max_depth: 0.3                     # [m]
      distance_tolerance: 0.003          # [m] triangle side lengths must agree within this
      min_side: 0.0025                   # [m] shortest side of a usable triangle
      max_hypotheses: 400                # [-] most marker-triangle hypotheses scored
      score_chunk: 300                   # [-] hypotheses per likelihood call (2000 at once take 3x as long)
      roll_steps: 72                     # [-] shaft hypotheses: roll samples about the axis (5 deg)
      shift_step: 0.001                  # [m] shaft hypotheses: axial step ...
      shift_count: 12                    # [-] ... this many each side of the markers' centroid
      coarse_candidates: 30              # [-] the best distinct hypotheses get a short refinement ...
      coarse_iterations: 3               # [-] ... of this many steps ...
      final_candidates: 5                # [-] ... and the best of those the full one
      distinct_translation: 0.003        # [m] two link-n_b poses closer than this ...
      distinct_rotation: 0.35            # [rad] ... and this (20 deg) are one hypothesis
    recovery:  # rcm_control/tracking/tracker.py: lost, weak, re-initialisation
      min_features: 4                    # [-] fewer detected markers (both images) = lost
      min_confidence: 0.5                # [-] matched share of the expected features below this = lost
      reinit_confidence: 0.8             # [-] below this the estimate is weak (a re-initialisation is tried)
      reinit_after: 2.0                  # [s] ... after this long weak, and at most this often
      reinit_margin: 0.5                 # [-] log-likelihood gain a re-initialisation must bring
      # lost or blind, the search runs at once (there is no estimate to keep publishing); weak only,
      # it runs over the next frames so that it never stalls the estimates (a whole search is
      # about 40 units of 4-60 ms: the hypotheses' generation, the likelihood of score_chunk
      # hypotheses, or one refinement): this many units per frame
      reinit_units_per_frame: 2          # [-]
      # an implausible estimate (lumped_bound) is first turned about its shaft by each of these (the
      # markers' near symmetry), refined briefly; the best plausible turn that explains the frame
      # replaces it, else the search runs
      twin_turns: [3.1415927, 1.5707963, -1.5707963]  # [rad]
    lumped_bound:  # rcm_control/lumped_bound.py: the lumped transforms the arm can produce
      # E = H FK(q + e) FK(q)^-1 is plausible when some reading error e within these bounds leaves a
      # hand-eye error H = T_bminus_b whose log (v, w) lies in |v/t_max|^2 + |w/r_max|^2 <= 1. An
      # implausible estimate is never output (lost, a re-initialisation at once) and implausible
      # initialisation candidates are discarded. A half turn about the shaft needs |e4| >= pi - |e4_true|.
      joint_error_max: [0.925025, 0.925025, 0.1835, 1.5707963]  # [rad, rad, m, rad] yaw, pitch, insertion,
                                         #     roll: the paper's e_max (53 deg, 0.1835 m, 90 deg; yaw as pitch)
      hand_eye_translation_max: 0.02     # [m] t_max: the calibration's translation error (bench: 10 mm)
      hand_eye_rotation_max: 0.0873      # [rad] r_max (5 deg; bench: 3 deg)
      solver_tolerance: 1.0e-8           # [-] relative tolerance of the bounded least squares
      max_evaluations: 50                # [-] most residual evaluations of it

# Synthetic evaluation of rcm-bench-tracker (rcm_control.bench.tracker). The trajectory is on the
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
    overlay_time: 6.0                  # [s] frame drawn in the PNG overlay (the last one if shorter)
    start_time: 0.0                    # [s] the sequence starts at this time of the trajectory
    # [s] --startup-sweep: cold starts at these trajectory times (run k uses seed + k) ...
    startup_starts: [0.0, 2.0, 4.0, 6.0, 8.0, 10.0, 12.0, 14.0, 16.0, 18.0]
    startup_duration: 3.5              # [s] ... each this long, without occlusion
    startup_target: 1.0                # [s] the sweep counts the starts converged within this
    # Information reference of each sweep start (rcm_control/tracking/observability.py): the RMS
    # tip-orientation error the in-view corrections leave at the MAP estimate, from the Fisher
    # information of the start's features at the true state (markers with detection_noise_px,
    # and these stds; lumped transform known, noise independent across frames: optimistic)
    information_line_rho_px: 0.8       # [px] shaft-line offset std
    information_line_theta_rad: 0.005  # [rad] shaft-line angle std
    information_outline_px: 1.0        # [px] jaw-outline point std normal to the jaw (a binary mask)
    information_fraction: 0.5          # [-] corrections determined: reference < this * converged_orientation
    # The tracked reference also keeps the lumped transform's error: a linearised Kalman filter
    # about the truth with the tracker's random walk (sigma_*_rate, motion gains; no drift model)
    information_lumped_sigma: [0.01, 0.05]  # [m, rad] its prior stds of the lumped transform
    # --roll-sweep: each start of startup_starts again with the particles turned about the shaft
    # after the first frame by each of these (0, 90 deg, a half turn), each run this long
    roll_offsets: [0.0, 1.5707963, 3.1415927]  # [rad]
    roll_sweep_duration: 2.0           # [s]
    wrong_hypothesis_rotation: 0.349   # [rad] still this far off after startup_target: a wrong hypothesis (20 deg)

# The tool rcm-bench-tracker --mismatch draws (rcm_control.tracking.render.ToolMismatch): how a
# real Large Needle Driver differs from config/tool/lnd_400006.yaml.
rcm_tracker_mismatch:
  ros__parameters:
    seed: 21                           # [-] seed of the marker shifts and radii
    shaft_radius_scale: 1.05           # [-] drawn shaft radius / model's (4.2 against 4.0 mm)
    wrist_radius_scale: 1.15           # [-] the wrist fork bulkier than the model's cylinder
    jaw_radius_scale: 0.5              # [-] thin jaw blades (0.375 against 0.75 mm)
    marker_shift: 0.0005               # [m] every marker moved up to this along its surface
    marker_radius_range: [0.0006, 0.0010]  # [m] drawn marker radii (model: 0.8 mm)
    jaw_marker_aspect: 0.4             # [-] jaw markers painted as thin strips (width / length)
    specular_gain: 0.6                 # [-] peak of the specular streaks (share of 255)
    specular_exponent: 40.0            # [-] headlight cosine exponent (narrow streaks)
    shading_strips: 24                 # [-] strips per shaded part (resolves the streaks)

# Tool calibration (rcm_control.tracking.tool_calibration): bundle adjustment of the marker
# positions and the shaft radius over a recording.
rcm_tool_calibration:
  ros__parameters:
    gate: 6.0                          # [px] marker association gate at the tracker's estimates
    huber: 2.0                         # [-] Huber threshold of the whitened residuals
    marker_px: 0.5                     # [px] std of a marker coordinate
    line_rho_px: 0.8                   # [px] std of a shaft line's offset
    line_theta_rad: 0.005              # [rad] std of a shaft line's angle
    line_gate_px: 15.0                 # [px] shaft-line association gate (offset)
    marker_sigma: 0.001                # [m] prior std of a marker position about the tool file
    radius_sigma: 0.0005               # [m] prior std of the shaft radius about the tool file
    correction_sigma: 0.05             # [rad] prior std of the corrections about the tracker's
    max_nfev: 60                       # [-] most function evaluations of the solver
    frames: 30                         # [-] CLI: frames recorded ...
    frame_step: 6                      # [-] ... one every this many bench frames (0.2 s) ...
    warmup: 1.5                        # [s] ... after this much of the recording ...
    start_time: 20.0                   # [s] ... which starts here on the bench trajectory (after
                                       #     the evaluated 20 s: the fit never sees those frames)
