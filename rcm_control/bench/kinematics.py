"""``rcm-bench-kinematics``: microseconds per call of FK, Jacobians and lumped-error evaluation."""

from __future__ import annotations

import argparse
import timeit

import numpy as np

from rcm_control.bench.record import write_json
from rcm_control.kinematics import PsmKinematics
from rcm_control.lumped_error import LumpedEstimate, imaginary_poses, lumped_transform

PROG = "rcm-bench-kinematics"
#: Timing repeats per call; the fastest is reported.
REPEAT = 5


def per_call_us(fn, number: int, repeat: int = REPEAT) -> float:
    return min(timeit.repeat(fn, number=number, repeat=repeat)) / number * 1e6


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog=PROG, description=__doc__)
    ap.add_argument("--number", type=int, default=20000, help="calls per timing repeat")
    ap.add_argument("--json", metavar="PATH", help="also write the figures to this JSON file")
    args = ap.parse_args(argv)
    if args.number < 1:
        ap.error(f"--number must be at least 1, got {args.number}")
    kin = PsmKinematics.from_config()
    q = np.array([0.1, -0.2, 0.12, 0.3, -0.4, 0.5])
    T_err = np.eye(4)
    est = LumpedEstimate(lumped_transform(kin, q, q + 0.01, T_err), np.zeros(kin.n_in))
    rows = [
        ("fk_link_poses_us", "FK all link frames (link_poses)", lambda: kin.link_poses(q)),
        ("fk_tool_tip_us", "FK tool tip (tip_pose)", lambda: kin.tip_pose(q)),
        ("link4_body_jacobian_us", "link-4 body Jacobian", lambda: kin.out_of_view_jacobian(q)),
        ("tool_body_jacobian_us", "tool body Jacobian", lambda: kin.body_jacobian(q, "tool_tip")),
        ("fk_and_jacobians_us", "FK + both Jacobians (evaluate)", lambda: kin.evaluate(q)),
        (
            "lumped_transform_us",
            "lumped transform (eq. 3)",
            lambda: lumped_transform(kin, q, q + 0.01, T_err),
        ),
        (
            "imaginary_chain_poses_us",
            "imaginary chain poses",
            lambda: imaginary_poses(kin, q, est, T_err),
        ),
    ]
    figures: dict[str, float] = {}
    print(f"{'call':36s} us/call  (min of {REPEAT} x {args.number})")
    for key, label, fn in rows:
        figures[key] = per_call_us(fn, args.number)
        print(f"{label:36s} {figures[key]:7.2f}")
    if args.json:
        settings = {"calls_per_repeat": args.number, "repeats": REPEAT}
        labels = {key: label for key, label, _ in rows}
        write_json(args.json, PROG, argv, settings, figures, labels=labels)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
