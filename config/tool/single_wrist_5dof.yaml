# An illustrative 5-DoF instrument with one wrist joint (the shape of a suction-irrigator tool):
# roll plus one wrist pitch, no jaw. Geometry is not a measured ISI tool: it reuses the LND roll
# and wrist-pitch rows and puts the tip 8 mm past the wrist. Same convention and units as the LND files.
name: single_wrist_5dof
description: Generic 5-DoF single-wrist tool (illustrative)
joints:
  - {name: roll, legacy_names: [outer_roll], type: revolute,
     alpha: 0.0, a: 0.0, theta: 0.0, d: 0.4162, offset: 0.0,
     lower: -4.53786, upper: 4.53786, max_velocity: 8.0}
  - {name: wrist_pitch, legacy_names: [outer_wrist_pitch], type: revolute,
     alpha: -1.5707963267948966, a: 0.0, theta: 0.0, d: 0.0, offset: -1.5707963267948966,
     lower: -1.39626, upper: 1.39626, max_velocity: 8.0}
# Tip frame 8 mm along x of the wrist-pitch link, z pointing along the tip.
tooltip_offset:
  - [0.0, 0.0, 1.0, 0.008]
  - [0.0, 1.0, 0.0, 0.0]
  - [-1.0, 0.0, 0.0, 0.0]
  - [0.0, 0.0, 0.0, 1.0]
jaw: null
markers:
  - {name: roll_1_front, link: 4, position: [-0.004, 0.0, -0.00625]}
  - {name: roll_1_back, link: 4, position: [0.004, 0.0, -0.00625]}
  - {name: roll_2_back, link: 4, position: [0.0, 0.004, 0.0]}
  - {name: roll_2_front, link: 4, position: [0.0, -0.004, 0.0]}
  - {name: tip_1, link: 5, position: [0.006, 0.0015, 0.0]}
  - {name: tip_2, link: 5, position: [0.006, -0.0015, 0.0]}
shaft: {link: 4, radius: 0.004, start: -0.40, stop: -0.008}
