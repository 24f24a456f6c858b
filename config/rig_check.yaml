# rcm-rig-check: preflight checklist of a live dVRK console and its stereo video
# (rcm_control/rig_check.py). These defaults describe the mock PSM (config/mock_psm.yaml); a real rig
# overrides them with --ros-args --params-file config/rigs/<rig>.yaml. Units in brackets.
rcm_rig_check:
  ros__parameters:
    arm_namespace: /PSM1              # the console's arm (topics /PSM1/...)
    arm: psm_classic                  # config/arm/<arm>.yaml: the joint names expected
    tool: lnd_400006                  # config/tool/<tool>.yaml the tracker and controller use
    arm_topics: [measured_js, setpoint_js, jaw/measured_js, measured_cp, local/measured_cp]
    arm_rate_hz: 100.0                # [Hz] the console's publish rate (dVRK default 100 Hz, -p option)
    rig: /endoscope                   # stereo namespace: {rig}/{left,right}/{image} and camera_info
    image: image_rect_color           # image topic name (image_raw for unrectified video)
    transport: raw                    # raw or compressed (.../compressed)
    image_qos: reliable               # reliable or best_effort (gscam use_sensor_data_qos)
    camera_rate_hz: 30.0              # [Hz] expected frame rate per eye
    min_rate_fraction: 0.6            # [-] a rate below 60 % of the expected one is a problem (loaded hosts)
    max_rate_fraction: 1.5            # [-] a rate above 150 % is a problem (two publishers on one topic?)
    listen_s: 3.0                     # [s] listening time from the first message received
    discovery_timeout_s: 5.0          # [s] longest extra wait for the first message and the latched operating_state, tool_type (discovery: 0.1-3 s on a loaded host)
    max_stereo_skew_s: 0.008          # [s] median |right - left| image stamp (a quarter frame at 30 Hz; skews past half a frame alias)
    max_stamp_age_s: 0.25             # [s] |local clock - stamp| on receipt (clock sync across hosts, latency)
    stereo_tolerance_px: 0.5          # [px] left/right P must share fx, fy, cx, cy within this
    min_baseline_m: 0.001             # [m] smallest plausible stereo baseline (dVRK endoscopes ~4-6 mm)
    max_baseline_m: 0.02              # [m] largest plausible stereo baseline
    registration_file: none           # dvrk_camera_registration JSON; none = not used (mock: camera_config hand-eye)
    registration_format: detect       # opencv, dvrk, suj or detect
    # suj entry only: the ECM's local/measured_cp at registration, 16 numbers row-major [m]; 0 = not given
    registration_ecm_local_cp: [0.0, 0.0, 0.0, 0.0,
                                0.0, 0.0, 0.0, 0.0,
                                0.0, 0.0, 0.0, 0.0,
                                0.0, 0.0, 0.0, 0.0]
    require_registration: false       # true on a real rig: no registration file is a problem
    require_tool_type: true           # the console publishes /<arm>/tool_type (dVRK >= 2.2)
    min_rcm_distance_m: 0.05          # [m] smallest plausible RCM-to-camera distance
    max_rcm_distance_m: 0.35          # [m] largest (the real PSM2 sample: 0.135 m)
