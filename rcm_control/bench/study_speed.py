"""``python -m rcm_control.bench.study_speed``: the study protocol's speed before and after, side by side.

The package and ``config/`` of a git revision (``--before``) are exported to a temporary
directory; ``rcm-bench-study`` then runs alternately from there and from this tree, ``--repeats``
times each, every run a fresh subprocess with the same arguments (default: the whole default
protocol on ``--jobs 2``). Printed per run: the load average before it, the wall time of the
rollouts and the controller steps per second; then the best of each side, the speed-up, and
whether ``results.csv`` is byte-identical between the runs of one side (the protocol is
deterministic) and between the two sides (it is not when the arithmetic changed).

Example: ``python -m rcm_control.bench.study_speed --before 38b390e --repeats 2``.
"""

from __future__ import annotations

import argparse
import os
import re
import shlex
import subprocess
import sys
import tarfile
import tempfile
from dataclasses import dataclass
from pathlib import Path

PROG = "rcm-bench-study-speed"
REPO = Path(__file__).resolve().parents[2]
#: The summary line of ``rcm-bench-study``.
_RUN_LINE = re.compile(r"(\d+) episodes, (\d+) controller steps in ([0-9.]+) s")


@dataclass(frozen=True)
class Run:
    """One ``rcm-bench-study`` run."""

    side: str
    index: int
    load_1min: float
    episodes: int
    steps: int
    wall_s: float
    csv: bytes

    @property
    def steps_per_s(self) -> float:
        """Controller steps per wall-clock second of the rollouts."""
        return self.steps / self.wall_s


def export_revision(rev: str, dest: Path) -> None:
    """``rcm_control/`` and ``config/`` of git revision ``rev`` into ``dest``.

    Raises:
        subprocess.CalledProcessError: ``rev`` is not a revision of this repository.
    """
    archive = dest / "before.tar"
    subprocess.run(
        ["git", "-C", str(REPO), "archive", "--format=tar", "-o", str(archive), rev,
         "rcm_control", "config"],
        check=True,
    )  # fmt: skip
    with tarfile.open(archive) as tar:
        tar.extractall(dest, filter="data")
    archive.unlink()


def run_study(side: str, index: int, root: Path, study_args: list[str], out: Path) -> Run:
    """One ``rcm-bench-study`` subprocess with ``root`` first on the path.

    Raises:
        RuntimeError: the run failed or printed no summary line.
    """
    load = os.getloadavg()[0]
    env = dict(os.environ, PYTHONPATH=str(root))
    env.pop("RCM_CONTROL_CONFIG_DIR", None)  # each side reads its own config/
    cmd = [sys.executable, "-m", "rcm_control.bench.study", *study_args, "--no-progress"]
    proc = subprocess.run(
        [*cmd, "--out", str(out)], cwd=root, env=env, capture_output=True, text=True
    )
    m = _RUN_LINE.search(proc.stdout)
    if proc.returncode != 0 or m is None:
        raise RuntimeError(f"{side} run {index} failed ({proc.returncode}): {proc.stderr[-2000:]}")
    return Run(
        side, index, load, int(m[1]), int(m[2]), float(m[3]), (out / "results.csv").read_bytes()
    )


def main(argv: list[str] | None = None) -> int:
    """Entry point."""
    ap = argparse.ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    ap.add_argument("--before", required=True, help="git revision of the 'before' code")
    ap.add_argument("--repeats", type=int, default=2, help="runs of each side (alternating)")
    ap.add_argument(
        "--study-args",
        default="--study both --jobs 2",
        help="arguments of rcm-bench-study for every run (default: the whole default protocol)",
    )
    ap.add_argument("--out", type=Path, default=None, help="keep the runs' outputs here")
    args = ap.parse_args(argv)
    if args.repeats < 1:
        ap.error(f"--repeats must be at least 1, got {args.repeats}")
    study_args = shlex.split(args.study_args)
    with tempfile.TemporaryDirectory(prefix="rcm-study-speed-") as tmp:
        tmp_dir = Path(tmp)
        before_root = tmp_dir / "before"
        before_root.mkdir()
        try:
            export_revision(args.before, before_root)
        except subprocess.CalledProcessError:
            print(f"{PROG}: cannot export revision {args.before!r}", file=sys.stderr)
            return 2
        out_dir = args.out or tmp_dir / "runs"
        runs: list[Run] = []
        print(f"rcm-bench-study {' '.join(study_args)}; before = {args.before}, after = {REPO}")
        print(
            "| side | run | load average (1 min) | episodes | controller steps | wall [s] | steps/s |"
        )
        print("|---|---|---|---|---|---|---|")
        for i in range(args.repeats):
            for side, root in (("before", before_root), ("after", REPO)):
                try:
                    r = run_study(side, i, root, study_args, out_dir / f"{side}_{i}")
                except RuntimeError as err:
                    print(f"{PROG}: {err}", file=sys.stderr)
                    return 1
                runs.append(r)
                print(
                    f"| {side} | {i + 1} | {r.load_1min:.2f} | {r.episodes} | {r.steps:,} | "
                    f"{r.wall_s:.1f} | {r.steps_per_s:,.0f} |",
                    flush=True,
                )
    best = {
        s: min((r for r in runs if r.side == s), key=lambda r: r.wall_s)
        for s in ("before", "after")
    }
    for s, r in best.items():
        same = len({x.csv for x in runs if x.side == s}) == 1
        print(
            f"best {s}: {r.wall_s:.1f} s, {r.steps_per_s:,.0f} steps/s; "
            f"results.csv identical over its {args.repeats} run(s): {same}"
        )
    print(
        f"speed-up {best['before'].wall_s / best['after'].wall_s:.2f}x; results.csv before == after: "
        f"{best['before'].csv == best['after'].csv}; controller steps before {best['before'].steps:,}, "
        f"after {best['after'].steps:,}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
