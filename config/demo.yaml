# The closed-loop demo (`make demo`): a simulated suture-thread grasp trial like the paper's Table III.
# Thread points are given in the PSM base frame of the TRUE robot and converted to the camera frame.
demo:
  controllers: [baseline, ik, rr]     # one trial per controller, in this order
  n_goals: 20                         # [-] random points along the thread (paper: 20)
  seed: 11                            # [-] seed of the thread points and their order
  thread_center: [0.0, 0.0, -0.118]   # [m] thread curve centre in the PSM base frame
  thread_span: [0.04, 0.016, 0.008]   # [m] curve extent along x, y, z (x: linear, y: arc, z: wave)
  roll_range: 0.6                     # [rad] tool roll at the grasp is drawn from +-roll_range
  wrist_range: 0.3                    # [rad] wrist pitch/yaw at the grasp are drawn from +-wrist_range
  approach_offset: 0.01               # [m] approach pose this far back along the tool axis
  jaw_opening: 0.349066               # [rad] jaw opening while approaching (20 deg, paper)
  jaw_closed: -0.1                    # [rad] jaw goal when grasping
  approach_timeout_s: 4.0             # [s] max time to reach the approach pose
  reach_timeout_s: 4.0                # [s] max time to reach the grasp pose
  settle_s: 0.3                       # [s] goal_reached must hold this long to count as reached
  startup_timeout_s: 90.0             # [s] max time for the nodes to come up and the tracker to lock
                                      #     (the first lock takes long on a loaded 2-core machine)
  success_tolerance_m: 0.00177        # [m] true jaw tip within this of the thread point: the half gap
                                      #     a 20 deg opening leaves at the tip (10.2 mm * sin 10 deg)
  target_rr_ik: 17                    # [-] paper target: RR and IK at least 17/20
  image_margin_px: 60.0               # [px] tool tip and wrist at grasp and approach stay this far inside
                                      #      both images (the tracker needs the markers in view)
  max_draws: 2000                     # [-] thread-point draws allowed to find n_goals such goals
  controller_rate_hz: 200.0           # [Hz] controller rate in the demo (the node default)
  camera_rate_hz: 30.0                # [Hz] mock endoscope rate in the demo (the node default): mock (+ its
                                      #      render process), tracker, controller and recorder share 2
                                      #      cores, and the tracker processes 11-16 pairs/s there
                                      #      (docs/demo/report.md)
