"""``rcm-bag make-sample``: write the shipped sample bag ``bags/sample`` (deterministic per seed).

The sample is what the recorder would write from the mock PSM node (``config/mock_psm.yaml``:
kinematics, hidden joint-reading errors, calibrated and true hand-eye, topic names): the arm
under an oscillating ``servo_jv`` (:class:`rcm_control.bag.synthetic.SessionSpec`), the
renderer's stereo images JPEG-compressed on ``<rig>/{left,right}/image_raw/compressed`` with
``camera_info``, ``measured_js``, ``jaw/measured_js``, the ``servo_jv`` commands and the ground
truth (true joints, true tool pose in the camera). Settings: ``config/sample_bag.yaml``.

Run::

    rcm-bag make-sample                  # writes bags/sample (refuses to overwrite)
    rcm-bag make-sample -o /tmp/s --seed 4 --duration 2 --force

The same seed and settings give the same bytes, so a regenerated bag is a new version in git only
when its content changed; nothing runs this but a user asking for it.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rcm_control.bag.messages import NS_PER_S, FloatArray
from rcm_control.bag.offline import OfflineSettings
from rcm_control.bag.synthetic import RecordingOptions, SessionSpec, record_mock_session
from rcm_control.bag.writer import BagWriterConfig
from rcm_control.camera import StereoCamera, load_hand_eye
from rcm_control.config import from_mapping, load_yaml, param, require
from rcm_control.exceptions import BagError, ConfigError, RcmError
from rcm_control.kinematics import PsmKinematics
from rcm_control.mock_psm import MockPsm, MockPsmConfig
from rcm_control.tracking.render import RenderConfig, StereoRenderer

NODE = "rcm_sample_bag"
_MIB = 2**20


@dataclass(frozen=True)
class SampleBagConfig:
    """Content of the sample bag (``config/sample_bag.yaml``, section ``rcm_sample_bag``)."""

    mock_psm_config: str = param("config file with the mock_psm node's parameters")
    output: str = param("bag directory written")
    seed: int = param("renderer noise seed [-]", 0, 2**31 - 1)
    start_time_s: float = param("bag time of the first message [s]", 0.0, 4e9)
    duration_s: float = param("bag time recorded [s]", 0.01, 600.0)
    joint_rate_hz: float = param("joint state rate [Hz]", 1.0, 1000.0)
    camera_rate_hz: float = param("stereo image rate [Hz]", 0.1, 120.0)
    jpeg_quality: int = param("JPEG quality [-]", 1, 100)
    qdot: tuple[float, ...] = param("servo_jv amplitude [rad/s, m/s]", -1.0, 1.0)
    qdot_period_s: float = param("period of the oscillating servo_jv [s]", 0.1, 1e3)
    max_size_mb: float = param("largest acceptable bag [MiB]", 0.1, 1e4)

    def __post_init__(self) -> None:
        ratio = self.joint_rate_hz / self.camera_rate_hz
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ConfigError(
                f"{NODE}.camera_rate_hz",
                self.camera_rate_hz,
                f"must divide joint_rate_hz ({self.joint_rate_hz})",
            )

    @classmethod
    def from_yaml(cls, name: str = "sample_bag") -> SampleBagConfig:
        """Build from ``config/<name>.yaml``.

        Raises:
            ConfigError: a missing or invalid value.
        """
        return from_mapping(cls, load_yaml(name, node=NODE), NODE)  # type: ignore[no-any-return]

    def spec(self) -> SessionSpec:
        """Timing and motion of the session."""
        period_ns = round(NS_PER_S / self.joint_rate_hz)
        return SessionSpec(
            start_ns=round(self.start_time_s * NS_PER_S),
            steps=math.floor(self.duration_s * self.joint_rate_hz) + 1,
            joint_period_ns=period_ns,
            frame_every=round(self.joint_rate_hz / self.camera_rate_hz),
            qdot=self.qdot,
            qdot_period_s=self.qdot_period_s,
        )


@dataclass(frozen=True)
class SampleSummary:
    """What :func:`make_sample_bag` wrote.

    Attributes:
        path: the bag directory.
        size_bytes: total size of its storage files [bytes].
        duration_s: bag time from the first to the last message [s].
        frames: stereo frames.
        uncorrected: (frames, 2) position [m] and rotation [rad] error of the uncorrected tool
            pose (calibrated hand-eye, FK of the readings) against the ground truth.
    """

    path: Path
    size_bytes: int
    duration_s: float
    frames: int
    uncorrected: FloatArray


def mock_psm_settings(mock_psm_config: str) -> tuple[dict[str, object], OfflineSettings]:
    """The mock PSM node's parameters, and offline settings on the mock PSM's topics.

    Raises:
        ConfigError: a missing or invalid value.
    """
    p = load_yaml(mock_psm_config, node="mock_psm")
    where = f"{mock_psm_config}.mock_psm"
    rig = str(require(p, "stereo_rig", where)).rstrip("/")
    s = dataclasses.replace(
        OfflineSettings.from_config(),
        left_image_topic=f"{rig}/left/image_raw",
        right_image_topic=f"{rig}/right/image_raw",
        measured_js_topic=require(p, "measured_js_topic", where),
        jaw_measured_js_topic=require(p, "jaw_measured_js_topic", where),
        ground_truth_tool_pose_topic=require(p, "ground_truth_tool_pose_topic", where),
    )
    return p, s


def make_sample_bag(
    cfg: SampleBagConfig, output: str | os.PathLike[str] | None = None, *, force: bool = False
) -> SampleSummary:
    """Write the sample bag (one storage file, never split).

    Args:
        cfg: content and size limit.
        output: bag directory (default ``cfg.output``).
        force: replace an existing bag directory.

    Raises:
        BagError: the output exists (without ``force``) or the result exceeds ``max_size_mb``
            (the bag is then removed).
        ConfigError: invalid mock PSM or camera configuration.
    """
    path = Path(output if output is not None else cfg.output)
    if path.exists():
        if not force:
            raise BagError(str(path), "exists; use --force to replace it")
        shutil.rmtree(path)
    p, settings = mock_psm_settings(cfg.mock_psm_config)
    where = f"{cfg.mock_psm_config}.mock_psm"
    kin = PsmKinematics.from_config(require(p, "arm", where), require(p, "tool", where))
    camera = str(require(p, "camera_config", where))
    T_c_b, T_c_bminus = load_hand_eye(camera)
    keys = {f.name for f in dataclasses.fields(MockPsmConfig)}
    arm = MockPsm(kin, from_mapping(MockPsmConfig, {k: p.get(k) for k in keys}, where), T_c_b)
    cam = StereoCamera.from_config(camera)
    renderer = StereoRenderer(kin, cam, RenderConfig.from_yaml(camera))
    options = RecordingOptions(
        jpeg_quality=cfg.jpeg_quality,
        camera_info=True,
        servo_jv_topic=str(require(p, "servo_jv_topic", where)),
        ground_truth_js_topic=str(require(p, "ground_truth_js_topic", where)),
    )
    spec = cfg.spec()
    writer = dataclasses.replace(
        BagWriterConfig.from_yaml(), max_file_size_bytes=0, max_file_duration_s=0.0
    )
    custom = {
        "generator": "rcm-bag make-sample (rcm_control.bag.make_sample)",
        "seed": str(cfg.seed),
        "mock_psm_config": cfg.mock_psm_config,
        "qdot": str(list(cfg.qdot)),
        "qdot_period_s": str(cfg.qdot_period_s),
        "jpeg_quality": str(cfg.jpeg_quality),
    }
    uncorrected = record_mock_session(
        path,
        arm,
        renderer,
        cam,
        T_c_bminus,
        settings,
        spec,
        np.random.default_rng(cfg.seed),
        writer_config=writer,
        options=options,
        custom_data=custom,
    )
    size = sum(f.stat().st_size for f in path.glob("*.mcap"))
    if size > cfg.max_size_mb * _MIB:
        shutil.rmtree(path)
        raise BagError(
            str(path), f"{size / _MIB:.1f} MiB exceeds max_size_mb {cfg.max_size_mb} (removed)"
        )
    duration = (spec.steps - 1) * spec.joint_period_ns / NS_PER_S
    return SampleSummary(path, size, duration, len(uncorrected), uncorrected)


def run(args: argparse.Namespace) -> int:
    """``rcm-bag make-sample`` (options in :mod:`rcm_control.bag.cli`): write, print size and error."""
    try:
        cfg = SampleBagConfig.from_yaml(args.config)
        changes: dict[str, object] = {}
        if args.seed is not None:
            changes["seed"] = args.seed
        if args.duration is not None:
            changes["duration_s"] = args.duration
        cfg = dataclasses.replace(cfg, **changes)
        out = make_sample_bag(cfg, args.output, force=args.force)
    except RcmError as err:
        print(f"rcm-bag make-sample: {err}", file=sys.stderr)
        return 1
    unc = out.uncorrected
    print(
        f"{out.path}: {out.duration_s:.2f} s, {out.frames} stereo frames, "
        f"{out.size_bytes / _MIB:.2f} MiB"
    )
    print(
        f"uncorrected tool pose vs truth: median {np.median(unc[:, 0]) * 1e3:.2f} mm, "
        f"{math.degrees(float(np.median(unc[:, 1]))):.2f} deg"
    )
    return 0
