# Large Needle Driver 420006 (S/Si tool, longer shaft): joints 4-6 (roll, wrist_pitch, wrist_yaw) and the jaw.
# Same DH convention and units as config/arm/*.yaml.
# Source: jhu-dvrk/sawIntuitiveResearchKit share/tool/LARGE_NEEDLE_DRIVER_420006.json (dvrk.md 1.2);
# marker and shaft geometry: the LND.json model of the UCSD trackers (tracking.md 2.2).
name: lnd_420006
description: Large Needle Driver 420006 (S/Si)
joints:
  - {name: roll, legacy_names: [outer_roll], type: revolute,
     alpha: 0.0, a: 0.0, theta: 0.0, d: 0.4670, offset: 0.0,
     lower: -4.53786, upper: 4.53786, max_velocity: 8.0}
  - {name: wrist_pitch, legacy_names: [outer_wrist_pitch], type: revolute,
     alpha: -1.5707963267948966, a: 0.0, theta: 0.0, d: 0.0, offset: -1.5707963267948966,
     lower: -1.39626, upper: 1.39626, max_velocity: 8.0}
  - {name: wrist_yaw, legacy_names: [outer_wrist_yaw], type: revolute,
     alpha: -1.5707963267948966, a: 0.0091, theta: 0.0, d: 0.0, offset: -1.5707963267948966,
     lower: -1.39626, upper: 1.39626, max_velocity: 8.0}
# Constant transform appended after the last joint ("rotation to match ISI convention"), row-major 4x4.
# dVRK measured_cp is this frame: on the wrist-yaw axis, z along the jaws.
tooltip_offset:
  - [0.0, -1.0, 0.0, 0.0]
  - [0.0, 0.0, 1.0, 0.0]
  - [-1.0, 0.0, 0.0, 0.0]
  - [0.0, 0.0, 0.0, 1.0]
jaw:
  name: jaw
  lower: -0.349066      # [rad]
  upper: 1.39626        # [rad]
  max_velocity: 8.0     # [rad/s]
  length: 0.0102        # [m] wrist-yaw axis to jaw tip, along z of the tool-tip frame
# Painted markers: link index (1-based DH link; 7 and 8 are the two jaws, rotated by +-jaw/2 about z6)
# and position [m] in that link frame.
markers:
  - {name: yaw_1, link: 8, position: [0.00075, 0.009, 0.0]}
  - {name: yaw_2, link: 7, position: [-0.00075, 0.0065, 0.0]}
  - {name: roll_1_front, link: 4, position: [-0.004, 0.0, -0.00625]}
  - {name: roll_1_back, link: 4, position: [0.004, 0.0, -0.00625]}
  - {name: roll_2_back, link: 4, position: [0.0, 0.004, 0.0]}
  - {name: roll_2_front, link: 4, position: [0.0, -0.004, 0.0]}
  - {name: pitch_2_front, link: 5, position: [0.00275, -0.00275, -0.00025]}
  - {name: pitch_2_back, link: 5, position: [0.00275, 0.00275, 0.00025]}
  - {name: pitch_1_back, link: 5, position: [0.0036, -0.0014, 0.003]}
  - {name: pitch_1_front, link: 5, position: [0.0036, 0.0014, -0.003]}
  - {name: pitch_3_front, link: 6, position: [0.0, 0.0, -0.00275]}
  - {name: pitch_3_back, link: 6, position: [0.0, 0.0, 0.00275]}
# Instrument shaft: a cylinder along z of `link`, from `start` to `stop` [m] along that axis.
shaft: {link: 4, radius: 0.004, start: -0.40, stop: -0.008}
