# Checks of a loaded hand-eye registration file (rcm_control/registration.py). Units in brackets.
rotation_tolerance: 1.0e-4     # [-] max |R^T R - I| entry and |det R - 1| of the rotation block
min_distance_m: 0.02           # [m] RCM-to-camera distance below this is implausible
max_distance_m: 0.5            # [m] and above this (the dVRK sample registration: 0.135 m)
