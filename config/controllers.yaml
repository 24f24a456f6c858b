# Controllers of paper Section IV (rcm_control.controllers), one section per component.
# Gain convention: the simulator/robot step is dt and qdot = -(alpha / dt) * (...), so one step of
# length dt moves the fraction alpha of the (estimated) error, as the paper's "alpha = 1/6 per
# iteration" does.
controller:
  alpha: 0.16666666666666666   # [1] fraction of the error removed per step (paper: 1/6)
  chain: full                  # full (tool tip, all joints) | out_of_view (link n_b, joints 1..n_b)
  min_lever_m: 1.0e-4          # [m] W entries (q3 cos q2, q3) below this count as singular (pinv cut-off)
  pinv_rcond: 1.0e-10          # [1] relative singular-value cut-off of the bilevel least squares and J_in^+

# IK controller (paper Section III-B): Levenberg-Marquardt on the erroneous chain in frame b+.
ik:
  max_iterations: 10           # [1] LM evaluations per control step at most (a warm start goes on next step)
  position_tolerance_m: 1.0e-5   # [m] success: position residual below this ...
  rotation_tolerance_rad: 1.0e-4 # [rad] ... and orientation residual below this
  rotation_weight_m_per_rad: 0.05  # [m/rad] weight of the rotation residual against the position one
  damping_initial: 1.0e-3      # [m] initial LM damping lambda (in the weighted residual's unit)
  damping_min: 1.0e-7          # [m] lower bound of lambda
  damping_max: 10.0            # [m] upper bound of lambda; above it the solver gives up (stalled)
  damping_factor: 10.0         # [1] lambda / this after an accepted step, lambda * this after a rejected one
  step_tolerance: 1.0e-10      # [rad or m] a joint step smaller than this ends the solve (stalled)
  stationarity_tolerance: 1.0e-4  # [1] local minimum: stop, unconverged, when |proj. J^T r| < this * |J| |r|
  on_failure: best_fit         # unconverged solve: best_fit (move to the least-squares fit) | hold (zero)
  warm_start: true             # start from the previous step's solution (else from the readings every step)

# Command safety stage (rcm_control.safety), applied to every command.
safety:
  velocity_scale: 1.0          # [1] allowed fraction of each joint's max_velocity (config/arm, config/tool)
  min_insertion_m: 0.0565      # [m] the guard's lower insertion limit (keeps link 4 > 4 cm past the RCM)
