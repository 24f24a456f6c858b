# lnd_400006: markers and shaft radius fitted by rcm_control.tracking.tool_calibration
# (marker RMS 1.543 -> 1.290 px over 197 pairs); everything else as lnd_400006.yaml.
name: lnd_400006
description: Large Needle Driver 400006 (Classic)
joints:
- name: roll
  legacy_names: [outer_roll]
  type: revolute
  alpha: 0.0
  a: 0.0
  theta: 0.0
  d: 0.4162
  offset: 0.0
  lower: -4.53786
  upper: 4.53786
  max_velocity: 8.0
- name: wrist_pitch
  legacy_names: [outer_wrist_pitch]
  type: revolute
  alpha: -1.5707963267948966
  a: 0.0
  theta: 0.0
  d: 0.0
  offset: -1.5707963267948966
  lower: -1.39626
  upper: 1.39626
  max_velocity: 8.0
- name: wrist_yaw
  legacy_names: [outer_wrist_yaw]
  type: revolute
  alpha: -1.5707963267948966
  a: 0.0091
  theta: 0.0
  d: 0.0
  offset: -1.5707963267948966
  lower: -1.39626
  upper: 1.39626
  max_velocity: 8.0
tooltip_offset:
- [0.0, -1.0, 0.0, 0.0]
- [0.0, 0.0, 1.0, 0.0]
- [-1.0, 0.0, 0.0, 0.0]
- [0.0, 0.0, 0.0, 1.0]
jaw: {name: jaw, lower: -0.698132, upper: 1.39626, max_velocity: 8.0, length: 0.0102}
markers:
- name: yaw_1
  link: 8
  position: [0.00075, 0.009, 0.0]
- name: yaw_2
  link: 7
  position: [-0.0008165, 0.0065547, 4.38e-05]
- name: roll_1_front
  link: 4
  position: [-0.004241, 0.0002819, -0.0061075]
- name: roll_1_back
  link: 4
  position: [0.0041266, -1.06e-05, -0.0061858]
- name: roll_2_back
  link: 4
  position: [0.0, 0.004, 0.0]
- name: roll_2_front
  link: 4
  position: [-2.8e-05, -0.0040316, -2.12e-05]
- name: pitch_2_front
  link: 5
  position: [0.00275, -0.00275, -0.00025]
- name: pitch_2_back
  link: 5
  position: [0.00275, 0.00275, 0.00025]
- name: pitch_1_back
  link: 5
  position: [0.0036, -0.0014, 0.003]
- name: pitch_1_front
  link: 5
  position: [0.0036365, 0.0012809, -0.0030199]
- name: pitch_3_front
  link: 6
  position: [2.75e-05, 0.0001387, -0.0028094]
- name: pitch_3_back
  link: 6
  position: [-7.32e-05, -1.52e-05, 0.0027379]
shaft: {link: 4, radius: 0.0041437, start: -0.4, stop: -0.008}
