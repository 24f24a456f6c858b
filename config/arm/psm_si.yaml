# dVRK S/Si PSM, arm joints 1-3. Same convention and units as psm_classic.yaml.
# Source: jhu-dvrk/sawIntuitiveResearchKit share/kinematic/PSM_Si.json (shared reference dvrk.md 1.2).
name: psm_si
description: S/Si dVRK Patient Side Manipulator (arm part)
joints:
  - {name: yaw, legacy_names: [outer_yaw], type: revolute,
     alpha: 1.5707963267948966, a: 0.0, theta: 0.0, d: 0.0, offset: 1.5707963267948966,
     lower: -2.964, upper: 2.964, max_velocity: 1.0}
  - {name: pitch, legacy_names: [outer_pitch], type: revolute,
     alpha: -1.5707963267948966, a: 0.0, theta: 0.0, d: 0.0, offset: -1.5707963267948966,
     lower: -1.265, upper: 1.301, max_velocity: 1.0}
  - {name: insertion, legacy_names: [outer_insertion], type: prismatic,
     alpha: 1.5707963267948966, a: 0.0, theta: 0.0, d: 0.0, offset: -0.4826,
     lower: 0.0, upper: 0.29, max_velocity: 0.2}
