# rcm-bench-closed-loop: the closed loop from the first goal at the node defaults. The mock PSM
# (camera at its own default rate), the tracker and the controller run as separate processes on
# loopback DDS; a user process enables and homes the arm, sends tool-tip goals and reads the true
# tool tip from the mock's ground truth. Units in brackets.
closed_loop:
  seed: 11                          # [-] the goals' random directions and distances
  runs: 4                           # [-] fresh starts of every process
  goals_per_run: 5                  # [-] goals one after the other in a run (the first is the cold start)
  first_goal_after_s: 5.0           # [s] the first goal is sent this long after the processes start
                                    #   (later if the arm is not enabled and homed by then)
  goal_distance_m: [0.010, 0.030]   # [m] each goal this far from the tool tip's pose at the run's
                                    #   first goal (random direction, same orientation)
  goal_image_margin_px: 80.0        # [px] ... projecting into both images this far from the border
  goal_draws: 1000                  # [-] a goal out of view is drawn again, up to this often
  ready_timeout_s: 90.0             # [s] the arm enabled and homed within this after the start
  reach_timeout_s: 20.0             # [s] a goal without goal_reached within this is a miss
  settle_s: 1.0                     # [s] the true error is read this long after goal_reached
  tolerance_m: 0.001                # [m] the target: the true error settle_s after goal_reached
