"""Real-time figures of a demo trial: joint-state gaps, command latency, the tracker's rate.

Pure functions of recorded times (seconds), so the demo's report and the tests share them:

- :func:`gap_figures`: gaps between consecutive ``measured_js`` header stamps (when the mock's
  physics step ran): a stalled arm shows as a long gap.
- :func:`latency_figures`: for each ``servo_jv``, its header stamp (the controller's clock when
  it computed the command) minus the header stamp of the newest ``measured_js`` before it (the
  mock's clock when it published the reading; both processes on one host): the controller's
  reaction across processes, plus up to one period in timer mode. Header stamps, not the
  recorder's receive times: a recorder short of CPU takes messages in bursts.
- :func:`tracker_figures`: the tracker node's diagnostics (``rate_hz``, ``frames`` and any
  dropped-frame count it publishes) as numbers.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

#: Percentiles reported [%].
P50, P99 = 50.0, 99.0


def gap_figures(stamps_s: Sequence[float]) -> dict[str, float | None]:
    """p50/p99/max [ms] of the gaps between consecutive stamps (sorted first); None if < 2."""
    t = np.sort(np.asarray(stamps_s, dtype=np.float64))
    if t.size < 2:
        return {"gap_p50_ms": None, "gap_p99_ms": None, "gap_max_ms": None}
    gaps = np.diff(t) * 1e3
    p50, p99 = np.percentile(gaps, (P50, P99))
    return {"gap_p50_ms": float(p50), "gap_p99_ms": float(p99), "gap_max_ms": float(gaps.max())}


def latency_figures(
    js_times_s: Sequence[float], jv_times_s: Sequence[float]
) -> dict[str, float | None]:
    """p50/p99 [ms] of ``servo_jv`` time minus the newest earlier ``measured_js`` time.

    Commands before the first joint state are left out; None when no command follows one.
    """
    js = np.sort(np.asarray(js_times_s, dtype=np.float64))
    jv = np.sort(np.asarray(jv_times_s, dtype=np.float64))
    idx = np.searchsorted(js, jv, side="right") - 1
    ok = idx >= 0
    if not np.any(ok):
        return {"latency_p50_ms": None, "latency_p99_ms": None}
    lat = (jv[ok] - js[idx[ok]]) * 1e3
    p50, p99 = np.percentile(lat, (P50, P99))
    return {"latency_p50_ms": float(p50), "latency_p99_ms": float(p99)}


def tracker_figures(
    diag_start: Mapping[str, str],
    diag_end: Mapping[str, str],
    camera_frames: int | None,
    window_s: float,
) -> dict[str, Any]:
    """The tracker's processed rate [Hz] and frames dropped over a window of ``window_s`` [s].

    From two of the tracker's diagnostics (at the window's start and end, 1 Hz apart at most):
    ``frames`` processed in the window and their rate; ``frames_dropped`` the growth of the
    tracker's own count when its diagnostics have a key with "drop" in it, else
    ``camera_frames - frames`` (stereo frames the camera published in the window that the tracker
    did not process; the counts are a diagnostics period apart, so a few frames either way).
    """

    def num(diag: Mapping[str, str], key: str) -> float | None:
        try:
            return float(diag[key])
        except (KeyError, ValueError):
            return None

    def grown(key: str) -> float | None:
        a, b = num(diag_start, key), num(diag_end, key)
        return None if b is None else b - (a or 0.0)

    frames = grown("frames")
    drop_key = next(
        (k for k in sorted(diag_end) if "drop" in k and num(diag_end, k) is not None), None
    )
    if drop_key is not None:
        dropped, source = grown(drop_key), f"tracker diagnostics {drop_key!r}"
    elif frames is not None and camera_frames is not None:
        dropped, source = max(0.0, camera_frames - frames), "camera frames - tracker frames"
    else:
        dropped, source = None, "none"
    return {
        "rate_hz": None if frames is None or window_s <= 0.0 else frames / window_s,
        "frames": frames,
        "frames_dropped": dropped,
        "dropped_source": source,
        "camera_frames": camera_frames,
    }
