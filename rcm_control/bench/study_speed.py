"""``python -m rcm_control.bench.study_speed``: the study protocol's speed before and after, side by side.

The package and ``config/`` of a git revision (``--before``) are exported to a temporary
directory; ``rcm-bench-study`` then runs alternately from there and from this tree, ``--repeats``
times each, every run a fresh subprocess with the same arguments (default: the whole default
protocol on ``--jobs 2``). Printed per run: the load average before it, the wall time of the
rollouts and the controller steps per second; then the best of each side, the speed-up, and
whether ``results.csv`` is byte-identical between the runs of one side (the protocol is
deterministic) and between the two sides (it is not when the arithmetic changed).

With ``--items`` it also runs every (study, method) work item of the protocol alone, before and
after alternately, each in a fresh subprocess that reports the CPU time of its rollout: on a
shared machine whose load changes by the minute, CPU seconds of interleaved items compare the
two codes more fairly than wall times of whole runs minutes apart.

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


_ITEM_CODE = """
import sys, time
from rcm_control.sim.batch import WorkItem, run_item
from rcm_control.sim.protocol import ProtocolConfig
proto = ProtocolConfig.from_yaml()
eps = int(sys.argv[3]) if sys.argv[3] != "-" else proto.episodes
item = WorkItem(sys.argv[1], sys.argv[2], proto.grid_levels_percent(), eps, proto.seed)
t0 = time.process_time()
_, steps = run_item(item)
print(steps, time.process_time() - t0)
"""


def run_item_cpu(root: Path, study: str, method: str, episodes: str) -> tuple[int, float]:
    """Controller steps and CPU seconds of one work item (all levels) run from ``root``.

    Raises:
        RuntimeError: the subprocess failed.
    """
    env = dict(os.environ, PYTHONPATH=str(root))
    env.pop("RCM_CONTROL_CONFIG_DIR", None)
    proc = subprocess.run(
        [sys.executable, "-c", _ITEM_CODE, study, method, episodes],
        cwd=root, env=env, capture_output=True, text=True,
    )  # fmt: skip
    if proc.returncode != 0:
        raise RuntimeError(f"item {study}/{method} from {root} failed: {proc.stderr[-2000:]}")
    steps, cpu = proc.stdout.split()[-2:]
    return int(steps), float(cpu)


def compare_items(before_root: Path, episodes: str) -> None:
    """Print the CPU time of every (study, method) item, before and after alternately."""
    print("| study | method | controller steps | CPU before [s] | CPU after [s] | speed-up |")
    print("|---|---|---|---|---|---|")
    tot = {"before": 0.0, "after": 0.0}
    n_steps = 0
    for study in ("out_of_view", "full"):
        for method in ("baseline", "ik", "ik_hold", "rr"):
            s_b, c_b = run_item_cpu(before_root, study, method, episodes)
            s_a, c_a = run_item_cpu(REPO, study, method, episodes)
            tot["before"] += c_b
            tot["after"] += c_a
            n_steps += s_a
            print(
                f"| {study} | {method} | {s_a:,}{'' if s_a == s_b else f' (before {s_b:,})'} | "
                f"{c_b:.2f} | {c_a:.2f} | {c_b / c_a:.2f}x |",
                flush=True,
            )
    print(
        f"all items: CPU before {tot['before']:.1f} s ({n_steps / tot['before']:,.0f} steps per "
        f"CPU second), after {tot['after']:.1f} s ({n_steps / tot['after']:,.0f}): "
        f"{tot['before'] / tot['after']:.2f}x; load average now {os.getloadavg()[0]:.2f}"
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
    ap.add_argument(
        "--items",
        default=None,
        metavar="EPISODES",
        help="also time each (study, method) item alone with this many episodes per level "
        "('-': the protocol's), before and after alternately, in CPU seconds",
    )
    ap.add_argument("--items-only", action="store_true", help="skip the whole runs")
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
        if args.items is not None:
            try:
                compare_items(before_root, args.items)
            except RuntimeError as err:
                print(f"{PROG}: {err}", file=sys.stderr)
                return 1
            if args.items_only:
                return 0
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
