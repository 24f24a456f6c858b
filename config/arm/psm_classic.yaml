# Classic dVRK PSM, arm joints 1-3 (yaw, pitch, insertion).
# Modified DH, cisst convention (robModifiedDH): T_{i-1,i} = RotX(alpha) TransX(a) RotZ(theta) TransZ(d).
# The offset is added to the joint value: revolute theta = theta + offset + q, prismatic d = d + offset + q.
# Source: jhu-dvrk/sawIntuitiveResearchKit share/kinematic/PSM.json (see shared reference dvrk.md 1.2).
# Units: alpha, theta, offset, revolute limits [rad]; a, d, prismatic limits [m];
# max_velocity [rad/s] or [m/s] (BerkeleyAutomation/FLSpegtransferHO motion/dvrkVariables.py v_max).
name: psm_classic
description: Classic dVRK Patient Side Manipulator (arm part)
joints:
  - {name: yaw, legacy_names: [outer_yaw], type: revolute,
     alpha: 1.5707963267948966, a: 0.0, theta: 0.0, d: 0.0, offset: 1.5707963267948966,
     lower: -1.588, upper: 1.588, max_velocity: 1.0}
  - {name: pitch, legacy_names: [outer_pitch], type: revolute,
     alpha: -1.5707963267948966, a: 0.0, theta: 0.0, d: 0.0, offset: -1.5707963267948966,
     lower: -0.925025, upper: 0.925025, max_velocity: 1.0}
  - {name: insertion, legacy_names: [outer_insertion], type: prismatic,
     alpha: 1.5707963267948966, a: 0.0, theta: 0.0, d: 0.0, offset: -0.4318,
     lower: 0.0, upper: 0.24, max_velocity: 0.2}
