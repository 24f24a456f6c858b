"""``rcm-bench-kinematics``: microseconds per call of FK, Jacobians and lumped-error evaluation."""

from __future__ import annotations

import argparse
import timeit

import numpy as np

from rcm_control.kinematics import PsmKinematics
from rcm_control.lumped_error import LumpedEstimate, imaginary_poses, lumped_transform


def per_call_us(fn, number: int) -> float:
    return min(timeit.repeat(fn, number=number, repeat=5)) / number * 1e6


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="rcm-bench-kinematics", description=__doc__)
    ap.add_argument("--number", type=int, default=20000, help="calls per timing repeat")
    args = ap.parse_args(argv)
    kin = PsmKinematics.from_config()
    q = np.array([0.1, -0.2, 0.12, 0.3, -0.4, 0.5])
    T_err = np.eye(4)
    est = LumpedEstimate(lumped_transform(kin, q, q + 0.01, T_err), np.zeros(kin.n_in))
    rows = [
        ("FK all link frames (link_poses)", lambda: kin.link_poses(q)),
        ("FK tool tip (tip_pose)", lambda: kin.tip_pose(q)),
        ("link-4 body Jacobian", lambda: kin.out_of_view_jacobian(q)),
        ("tool body Jacobian", lambda: kin.body_jacobian(q, "tool_tip")),
        ("FK + both Jacobians (evaluate)", lambda: kin.evaluate(q)),
        ("lumped transform (eq. 3)", lambda: lumped_transform(kin, q, q + 0.01, T_err)),
        ("imaginary chain poses", lambda: imaginary_poses(kin, q, est, T_err)),
    ]
    print(f"{'call':36s} us/call  (min of 5 x {args.number})")
    for name, fn in rows:
        print(f"{name:36s} {per_call_us(fn, args.number):7.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
