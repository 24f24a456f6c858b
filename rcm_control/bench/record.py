"""The JSON a benchmark writes with ``--json PATH``: its figures, the command and the machine.

One layout for every file of ``docs/bench/``::

    {"command": "rcm-bench-kinematics --number 20000 --json ...",
     "machine": {"cpu_model": ..., "cpu_count": ..., "load_avg_1min": ..., "python": ...,
                 "numpy": ..., "pinocchio": ...},
     "settings": {...},    # what the run was asked to do (counts, durations, with units in the key)
     "figures": {...},     # what it measured, units in the key (``fk_tool_tip_us``, ``rate_hz``)
     "labels": {...}}      # optional: the printed row name of a figure key

No dates and no host names: the history of a figure lives in git. A figure that could not be
measured (no sample) is ``null``; floats keep :data:`SIGNIFICANT` significant digits.
"""

from __future__ import annotations

import json
import math
import os
import platform
import shlex
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

#: Significant digits kept of every float written (more than any figure prints).
SIGNIFICANT = 6


def cpu_model(cpuinfo: str | os.PathLike[str] = "/proc/cpuinfo") -> str:
    """The CPU's model name from ``/proc/cpuinfo`` (``platform.processor()`` where it has none)."""
    try:
        text = Path(cpuinfo).read_text()
    except OSError:
        text = ""
    for line in text.splitlines():
        key, _, value = line.partition(":")
        if key.strip() in ("model name", "Model", "Hardware") and value.strip():
            return value.strip()
    return platform.processor() or platform.machine() or "unknown"


def machine() -> dict[str, Any]:
    """The facts of the machine a timing depends on (no host name)."""
    import pinocchio

    return {
        "cpu_model": cpu_model(),
        "cpu_count": os.cpu_count(),
        "load_avg_1min": os.getloadavg()[0],
        "python": platform.python_version(),
        "numpy": np.__version__,
        "pinocchio": pinocchio.__version__,
    }


def command(prog: str, argv: Sequence[str] | None) -> str:
    """The command line as typed: ``prog`` and its arguments (``sys.argv[1:]`` by default)."""
    return shlex.join([prog, *(sys.argv[1:] if argv is None else argv)])


def tidy(value: Any) -> Any:
    """``value`` ready for JSON: non-finite floats as ``None``, floats to :data:`SIGNIFICANT` digits."""
    if isinstance(value, Mapping):
        return {str(k): tidy(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [tidy(v) for v in value]
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        x = float(value)
        if not math.isfinite(x):
            return None
        return x if x == 0.0 else round(x, SIGNIFICANT - 1 - math.floor(math.log10(abs(x))))
    return value


def document(
    prog: str,
    argv: Sequence[str] | None,
    settings: Mapping[str, Any],
    figures: Mapping[str, Any],
    labels: Mapping[str, str] | None = None,
) -> dict[str, Any]:
    """The JSON document of one benchmark run (see the module docstring)."""
    doc = {
        "command": command(prog, argv),
        "machine": tidy(machine()),
        "settings": tidy(settings),
        "figures": tidy(figures),
    }
    if labels:
        doc["labels"] = dict(labels)
    return doc


def write_json(
    path: str | os.PathLike[str],
    prog: str,
    argv: Sequence[str] | None,
    settings: Mapping[str, Any],
    figures: Mapping[str, Any],
    labels: Mapping[str, str] | None = None,
) -> dict[str, Any]:
    """Write :func:`document` to ``path`` (parents created); returns the document."""
    doc = document(prog, argv, settings, figures, labels)
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n")
    return doc
