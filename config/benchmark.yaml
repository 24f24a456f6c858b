# Simulation study of paper Section V-A (rcm_control.sim.protocol / rcm-bench-study).
protocol:
  episodes: 50                 # [1] random start/end configurations per error level
  levels: 51                   # [1] test i = 1..levels applies e = +-(i-1)/(levels-1) * e_max
  table_levels_percent: [0.0, 33.3, 66.7, 83.3, 100.0]  # [%] columns of Tables I/II
  add_table_levels: true       # also run the table levels off the 51-level grid (33.3, 66.7, 83.3)
  threshold_percent: 83.3      # [%] level at which |e_4| reaches tau = 75 deg (marked in the figure)
  e_max:                       # worst-case out-of-view reading errors (paper: 0, 53 deg, 0.1835 m, 90 deg)
    yaw_deg: 0.0               # [deg]
    pitch_deg: 53.0            # [deg]
    insertion_m: 0.1835        # [m]
    roll_deg: 90.0             # [deg]
  steps: 600                   # [1] control steps per episode
  goal_steps: 60               # [1] the goal moves from start to end pose during the first steps, then holds
  dt_s: 0.1                    # [s] simulator step (qdot = -(alpha/dt)(...): alpha of the error per step)
  converged_position_mm: 1.0   # [mm] converged: within this distance of the final goal ...
  converged_rotation_deg: 0.5  # [deg] ... and this angle (the episode then ends)
  seed: 20250101               # [1] root seed of the episode sampling
  converged_median_mm: 2.0     # [mm] summary: a median final position error below this ...
  converged_median_deg: 1.0    # [deg] ... and orientation error below this counts as "converges"

sampling:
  insertion_lower_m: 0.0565    # [m] lower insertion limit of sampled joints (+ 0.1835 = 0.24 upper)
  roll_range_rad: [-3.141592653589793, 3.141592653589793]  # [rad] sampled roll range (joint limit +-4.54)
  in_view_range_fraction: 0.9  # [1] in-view joints sampled in this fraction of their range (full-chain study)

camera:                        # true (= calibrated: no hand-eye error here) base pose in the camera
  position_m: [0.0, 0.0, 0.15] # [m] RCM in the camera frame
  rpy_rad: [3.141592653589793, 0.0, 0.0]  # [rad] roll-pitch-yaw of the base in the camera frame

# Methods compared: controller name (rcm_control.controllers.CONTROLLER_NAMES) plus IK overrides.
# "rr" is eq. 13 in the out-of-view study and the bilevel law in the full study.
methods:
  baseline: {controller: baseline, label: Baseline}
  ik: {controller: ik, label: "Ours(IK)"}
  ik_hold: {controller: ik, on_failure: hold, label: "IK (hold on failure)"}
  rr: {controller: rr, label: "Ours(RR)"}

# The paper's Tables I and II (median, IQR/2) at 0, 33, 66, 83.3, 100 %, for the summary.
paper:
  out_of_view:
    baseline:
      final_pos_mm: [[0.8, 0.3], [70.3, 26.3], [127.5, 35.7], [146.9, 39.1], [156.2, 38.9]]
      final_ori_deg: [[0.5, 0.1], [36.2, 12.1], [71.2, 22.6], [86.1, 37.1], [106.7, 71.9]]
      track_pos_mm: [[14.4, 6.2], [46.8, 14.6], [83.8, 26.7], [96.7, 31.9], [108.0, 33.5]]
      track_ori_deg: [[10.8, 4.2], [23.5, 6.5], [42.3, 11.9], [48.4, 17.9], [61.7, 26.6]]
    ik:
      final_pos_mm: [[0.7, 0.3], [1.0, 0.2], [1.0, 0.3], [1.3, 62.2], [67.2, 81.7]]
      final_ori_deg: [[0.5, 0.1], [0.3, 0.2], [0.4, 14.9], [37.5, 65.3], [73.0, 68.6]]
      track_pos_mm: [[19.2, 7.8], [72.6, 24.7], [80.6, 37.1], [103.8, 34.9], [129.1, 32.5]]
      track_ori_deg: [[12.0, 5.9], [43.2, 25.4], [56.5, 33.4], [69.9, 35.3], [103.3, 27.2]]
    rr:
      final_pos_mm: [[0.6, 0.3], [0.8, 0.4], [0.8, 0.3], [1.0, 10.5], [72.1, 49.0]]
      final_ori_deg: [[0.5, 0.1], [0.4, 0.1], [0.4, 0.1], [0.5, 3.8], [35.7, 25.6]]
      track_pos_mm: [[14.9, 5.9], [13.8, 6.9], [11.5, 8.7], [24.3, 16.4], [59.0, 29.7]]
      track_ori_deg: [[9.2, 3.9], [9.8, 5.0], [10.9, 5.5], [15.3, 7.5], [34.1, 17.9]]
  full:
    baseline:
      final_pos_mm: [[0.5, 0.2], [79.0, 28.6], [134.8, 46.2], [146.7, 62.1], [154.2, 60.1]]
      final_ori_deg: [[0.4, 0.1], [34.2, 13.9], [72.1, 27.8], [89.1, 39.6], [96.2, 72.0]]
      track_pos_mm: [[13.4, 5.0], [51.5, 13.8], [91.7, 34.8], [106.8, 44.4], [111.6, 43.5]]
      track_ori_deg: [[11.4, 4.4], [23.7, 8.4], [43.2, 22.3], [51.8, 29.5], [60.5, 37.6]]
    ik:
      final_pos_mm: [[0.6, 0.2], [0.7, 0.4], [0.9, 0.3], [1.0, 0.1], [33.2, 37.6]]
      final_ori_deg: [[0.4, 0.1], [0.4, 0.1], [0.3, 0.1], [0.4, 0.1], [29.4, 42.4]]
      track_pos_mm: [[13.9, 5.3], [12.6, 6.0], [12.9, 8.0], [20.8, 13.2], [57.8, 43.5]]
      track_ori_deg: [[11.7, 4.4], [11.1, 4.3], [11.4, 5.0], [13.1, 6.8], [26.1, 45.0]]
    rr:
      final_pos_mm: [[0.5, 0.2], [0.6, 0.4], [1.0, 0.3], [1.0, 10.3], [78.6, 42.1]]
      final_ori_deg: [[0.4, 0.1], [0.4, 0.1], [0.4, 0.1], [0.4, 5.0], [32.5, 65.2]]
      track_pos_mm: [[13.5, 4.7], [11.7, 5.6], [11.9, 7.9], [26.3, 15.9], [60.0, 38.1]]
      track_ori_deg: [[11.1, 4.0], [10.1, 3.8], [11.0, 4.3], [15.4, 8.1], [27.6, 56.3]]

quick:                         # rcm-bench-study --quick
  episodes: 10                 # [1] episodes per level
  levels_percent: [0.0, 33.3, 66.7, 83.3, 100.0]  # [%]

report:
  min_chunk_episodes: 2700     # [1] smallest work item of a (study, method) split over --jobs: the default
                               # protocol (54 levels x 50) runs one batch per (study, method), about 16 % less
                               # CPU than two halves (numpy call overheads), and its 8 items balance over 2 jobs
  differ_relative: 0.5         # [1] summary: a cell "differs" when |ours - paper| > this * paper ...
  differ_absolute_mm: 3.0      # [mm] ... and by more than this (positions) ...
  differ_absolute_deg: 3.0     # [deg] ... or this (orientations)
  baseline_fail_mm: 10.0       # [mm] claim check: the baseline "fails" above this median final error

# Sweeps beyond the paper (rcm_control.sim.sweep, rcm-bench-study --sweep NAME): the protocol above
# with one more factor. values/quick_values are the factor's levels (units: the factor's name).
sweeps:
  tracker_noise:
    title: "Estimate noise (out-of-view chain, Ours(RR))"
    study: out_of_view
    methods: [rr]
    factor: noise_scale          # [1] multiples of noise_scale_1
    values: [0.0, 1.0, 4.0, 16.0, 64.0]
    noise_scale_1:               # per-axis std of the tracked link-4 pose at scale 1: the tracker bench's
      position_mm: 0.14          # [mm] median tip errors (0.21 mm, 0.57 deg, docs/tracker/bench.json)
      rotation_deg: 0.37         # [deg] divided by 1.54, the median of |N(0, I_3)|
    levels_percent: [0.0, 33.3, 66.7, 75.0, 83.3, 91.7, 100.0]  # [%]
    episodes: 50                 # [1] per level and value
    quick_values: [0.0, 64.0]
    quick_levels_percent: [0.0, 33.3]  # [%]
    quick_episodes: 4            # [1]
  tracker_latency:
    title: "Estimate latency (out-of-view chain, Ours(RR))"
    study: out_of_view
    methods: [rr]
    factor: latency_steps        # [control steps] age of the lumped estimate (dt_s each)
    values: [0, 1, 2, 4, 8, 16]
    levels_percent: [0.0, 33.3, 66.7, 75.0, 83.3, 91.7, 100.0]  # [%]
    episodes: 50                 # [1]
    quick_values: [0, 16]
    quick_levels_percent: [0.0, 66.7]  # [%]
    quick_episodes: 4            # [1]
  tracker_rate:
    title: "Estimate update period (out-of-view chain, Ours(RR))"
    study: out_of_view
    methods: [rr]
    factor: period_steps         # [control steps] the estimate is measured every k steps and held
    values: [1, 2, 5, 10, 20]
    levels_percent: [0.0, 33.3, 66.7, 75.0, 83.3, 91.7, 100.0]  # [%]
    episodes: 50                 # [1]
    quick_values: [1, 20]
    quick_levels_percent: [0.0, 66.7]  # [%]
    quick_episodes: 4            # [1]
  arm_bound:
    title: "The bound for two arms (out-of-view chain, Ours(RR))"
    study: out_of_view
    methods: [rr]
    factor: arm                  # config/arm/<value>.yaml with its tool
    values: [psm_classic, psm_si]
    tools: {psm_classic: lnd_400006, psm_si: lnd_420006}
    levels_percent: [0.0, 10.0, 20.0, 30.0, 40.0, 45.0, 50.0, 55.0, 60.0, 65.0, 70.0, 75.0, 80.0, 85.0,
                     90.0, 95.0, 100.0]  # [%]
    episodes: 40                 # [1]
    quick_values: [psm_classic, psm_si]
    quick_levels_percent: [30.0]  # [%]
    quick_episodes: 3            # [1]
  tool_5dof:
    title: "The 5-DoF tool in the full chain (Classic arm)"
    study: full
    methods: [ik, rr]
    factor: tool                 # config/tool/<value>.yaml on the arm of config/kinematics.yaml
    values: [lnd_400006, single_wrist_5dof]
    levels_percent: [0.0, 33.3, 66.7, 83.3, 100.0]  # [%]
    episodes: 20                 # [1]
    quick_values: [single_wrist_5dof]
    quick_levels_percent: [0.0]  # [%]
    quick_episodes: 2            # [1]
  cable:
    title: "Cable hysteresis and drift of the out-of-view readings (Ours(RR))"
    study: out_of_view
    methods: [rr]
    factor: cable_scale          # [1] multiples of cable_scale_1
    values: [0.0, 1.0, 4.0, 16.0]
    cable_scale_1:               # ASSUMED magnitudes: no citable per-joint dVRK figure found
      hysteresis:                # reading lags the motion by this (direction of the last motion)
        yaw_deg: 0.5             # [deg]
        pitch_deg: 0.5           # [deg]
        insertion_mm: 0.5        # [mm]
        roll_deg: 1.0            # [deg]
      drift:                     # slow growth of the reading error's magnitude
        yaw_deg_per_s: 0.01      # [deg/s]
        pitch_deg_per_s: 0.01    # [deg/s]
        insertion_mm_per_s: 0.01 # [mm/s]
        roll_deg_per_s: 0.02     # [deg/s]
    levels_percent: [0.0, 33.3, 66.7, 75.0, 83.3, 91.7]  # [%]
    episodes: 40                 # [1]
    quick_values: [16.0]
    quick_levels_percent: [0.0]  # [%]
    quick_episodes: 2            # [1]
