# The shipped sample bag bags/sample (rcm-bag make-sample): a synthetic recording of the mock PSM
# node (config/mock_psm.yaml: arm, hidden joint errors, camera, topics) under an oscillating
# servo_jv, with JPEG-compressed stereo images. Deterministic per seed. Units in brackets.
rcm_sample_bag:
  ros__parameters:
    mock_psm_config: mock_psm         # config/<name>.yaml with the mock_psm node's parameters
    output: "bags/sample"             # bag directory written (relative to cwd)
    seed: 3                           # [-] seed of the renderer's noise
    start_time_s: 1700000000.0        # [s] bag time of the first message (epoch)
    duration_s: 10.5                  # [s] bag time recorded (>= 10 s)
    joint_rate_hz: 100.0              # [Hz] measured_js, jaw, ground truth, servo_jv (mock PSM default)
    camera_rate_hz: 10.0              # [Hz] stereo images + camera_info (a divisor of joint_rate_hz)
    jpeg_quality: 90                  # [1-100] JPEG quality of the compressed images
    # servo_jv = qdot cos(2 pi t / qdot_period_s): the arm oscillates about mock_psm initial_q
    qdot: [0.05, 0.03, 0.002, 0.3, 0.1, 0.1]   # [rad/s, rad/s, m/s, rad/s, rad/s, rad/s] amplitude
    qdot_period_s: 10.0               # [s] one full oscillation
    max_size_mb: 20.0                 # [MiB] the generator refuses to leave a bigger bag
