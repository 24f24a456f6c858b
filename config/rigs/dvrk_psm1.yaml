# A real dVRK: Classic PSM1 with a Large Needle Driver 400006, a dvrk_video stereo rig (two gscam
# nodes + image_proc) named jhu_daVinci, 30 Hz, reliable QoS, a dvrk_camera_registration file.
# One parameters file for several nodes (docs/real-dvrk.md):
#   rcm_tracker --ros-args --params-file config/rigs/dvrk_psm1.yaml
#   python -m rcm_control.nodes.rig_check_node --ros-args --params-file config/rigs/dvrk_psm1.yaml
# Only the values that differ from config/tracker_node.yaml and config/rig_check.yaml. Edit the
# rig name, the registration path and the tool to yours. Units in brackets.
rcm_tracker:
  ros__parameters:
    arm: psm_classic                  # psm_si for a Si PSM
    tool: lnd_400006                  # must model the console's /PSM1/tool_type (config/tool_types.yaml)
    rig: /jhu_daVinci                 # dvrk_video's rig_name
    image: image_rect_color           # image_proc's rectified colour images (image_raw + rectify: true also works)
    transport: raw                    # compressed for a rig that streams .../image_rect_color/compressed
    image_qos: reliable               # best_effort when gscam runs with use_sensor_data_qos
    rectify: false
    camera_model: camera_info         # fx, fy, cx, cy and baseline from the calibrated camera_info P
    nominal_frame_rate_hz: 30.0       # [Hz] the frame grabber's rate (sync slop = half a frame)
    video_latency_s: 0.0              # [s] capture latency of your grabber (stamps are taken on arrival); measure it
    registration_file: registration/PSM1-registration-open-cv.json   # dvrk_camera_registration output (OpenCV convention)
    registration_format: opencv
    live_base_frame: false            # true only when the console's base-frame is the camera (dVRK file) and the ECM moves
    measured_js_topic: /PSM1/measured_js
    jaw_measured_js_topic: /PSM1/jaw/measured_js
    tool_type_topic: /PSM1/tool_type
    measured_cp_topic: /PSM1/measured_cp
    local_measured_cp_topic: /PSM1/local/measured_cp
    base_minus_frame_id: PSM1_base_calibrated
    base_plus_frame_id: PSM1_base_lumped

rcm_rig_check:
  ros__parameters:
    arm_namespace: /PSM1
    arm: psm_classic
    tool: lnd_400006
    arm_rate_hz: 100.0                # [Hz] the console's -p publish rate
    rig: /jhu_daVinci
    image: image_rect_color
    transport: raw
    image_qos: reliable
    camera_rate_hz: 30.0              # [Hz]
    min_rate_fraction: 0.8            # [-] a dedicated host keeps its rates: 80 % of nominal
    max_stamp_age_s: 0.1              # [s] arm and video hosts synchronised (chrony/NTP) within a few ms
    registration_file: registration/PSM1-registration-open-cv.json
    registration_format: opencv
    require_registration: true
    require_tool_type: true
