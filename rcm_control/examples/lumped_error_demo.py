"""``rcm-kinematics-demo``: kinematics and lumped-error demonstration (no ROS).

Prints the stability bound tau from the pitch limits, then builds a true chain with out-of-view
joint errors and a hand-eye error, and shows that the lumped transform makes the tool pose exact
while the individual joints stay wrong.
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from rcm_control.kinematics import PsmKinematics
from rcm_control.linalg import exp6, position_orientation_error
from rcm_control.lumped_error import LumpedEstimate, imaginary_poses, lumped_transform
from rcm_control.stability import stable_pair, tau_for


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--arm", default=None)
    ap.add_argument("--tool", default=None)
    args = ap.parse_args(argv)
    kin = PsmKinematics.from_config(args.arm, args.tool)
    tau = tau_for(kin)
    print(f"model {kin.name}: joints {list(kin.joint_names)}, n_b = {kin.n_out}")
    print(f"shaft offset (RCM to link {kin.n_out} at zero insertion): {kin.shaft_offset:+.4f} m")
    print(f"stability bound tau from pitch limits: {math.degrees(tau):.2f} deg")
    T_c_bminus = exp6(np.array([0.0, 0.0, 0.15, math.pi, 0.0, 0.0]))
    T_bminus_b = exp6(np.array([0.008, -0.004, 0.003, 0.03, -0.02, 0.01]))
    print("\n reading error e4 | stable pair | uncorrected tip err | lumped-chain tip err")
    for e4_deg in (10.0, 45.0, 70.0, 80.0):
        q_read = np.array([0.2, -0.3, 0.12, 0.4, 0.2, -0.1])
        e = np.array([0.0, 0.2, 0.01, math.radians(e4_deg), 0.05, -0.04])
        q_true = q_read + e
        T_true = T_c_bminus @ T_bminus_b @ kin.tip_pose(q_true)
        T_uncorrected = T_c_bminus @ kin.tip_pose(q_read)
        est = LumpedEstimate(lumped_transform(kin, q_read, q_true, T_bminus_b), e[kin.n_out :])
        _, T_lumped = imaginary_poses(kin, q_read, est, T_c_bminus)
        du, ru = position_orientation_error(T_uncorrected, T_true)
        dl, rl = position_orientation_error(T_lumped, T_true)
        print(
            f" {e4_deg:14.1f} deg | {stable_pair(kin, q_true, q_read)!s:11} | "
            f"{du * 1e3:7.2f} mm {math.degrees(ru):6.2f} deg | {dl * 1e3:.1e} mm "
            f"{math.degrees(rl):.1e} deg"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
