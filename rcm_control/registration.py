r"""Hand-eye registration files of the dVRK camera registration tool, and the live base frame.

Frames: ``cam`` is the camera's OpenCV optical frame (x right, y down, z forward); ``base`` is the
PSM base frame (its origin is the RCM); ``T_a_b`` maps coordinates in ``b`` to ``a``.

The tool (jhu-dvrk/dvrk_camera_registration) writes three shapes of file:

``opencv``
    ``{"base-frame": {"reference-frame": <camera frame>, "transform": 4x4}}``, the transform being
    ``T_cam_base`` (``<arm>-registration-open-cv.json``).
``dvrk``
    the same keys, transform ``F @ T_cam_base`` with ``F = diag(-1, -1, 1, 1)`` (x and y of the
    camera flipped, the dVRK's camera convention); the tool writes it as a bare
    ``"base-frame": {...}`` fragment meant to be pasted into ``console-xxx.json``
    (``<arm>-registration-dVRK.json``).
``suj``
    ``{"name": <arm>, "measured_cp": 4x4}``, a ``suj-fixed.json`` entry written when an ECM is used:
    ``T_ecm_local @ F @ T_cam_base`` with ``T_ecm_local`` the ECM's ``local/measured_cp`` at
    registration time, which the caller must supply to recover ``T_cam_base``.

The format is named by the caller or detected from the content and the file name (the tool's own
names), never guessed: a file that fits more than one format, or whose name and content disagree,
raises :class:`RegistrationFormatError`. The loaded transform is checked (a proper rotation within
``rotation_tolerance``, RCM-to-camera distance in ``[min_distance_m, max_distance_m]``, both from
``config/registration.yaml``).

Live base frame (:func:`live_base_frame`, the tracker node's ``live_base_frame: true``): with the
registration's dVRK copy pasted into the console as the arm's ``base-frame`` (reference frame the
camera), the console reports ``measured_cp`` in the camera frame (dVRK convention) and
``local/measured_cp`` in the arm's own base, so ``F @ measured_cp @ inverse(local/measured_cp)``
is ``T_cam_base`` now, following the ECM when it moves. It assumes both poses come from the same
console cycle (equal stamps), one rigid base transform between them (the SUJ/registration base
frame), and that the camera is the reference frame; with any other reference frame (``ECM`` from
``suj-fixed.json`` with no camera registration) the product is ``T_ref_base``, not the hand-eye.
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from rcm_control.config import from_mapping, load_yaml, param
from rcm_control.exceptions import ConfigError, InputError
from rcm_control.linalg import inverse
from rcm_control.validation import as_array, as_transform

FloatArray = npt.NDArray[np.float64]

FORMATS = ("opencv", "dvrk", "suj")
#: ``diag(-1, -1, 1, 1)``: OpenCV optical camera frame <-> the dVRK's camera frame (self-inverse).
FLIP_XY = np.diag([-1.0, -1.0, 1.0, 1.0])
#: File-name patterns of the tool's outputs (case-insensitive).
_NAME_HINTS = {"opencv": re.compile(r"open[-_]?cv", re.I), "dvrk": re.compile(r"dvrk", re.I)}


class RegistrationError(ConfigError):
    """A registration file cannot be used.

    Attributes:
        path: the file.
        key, value, reason: as :class:`ConfigError` (``key`` names the file and the field).
    """

    def __init__(self, path: str | os.PathLike[str], field: str, value: Any, reason: str) -> None:
        self.path = str(path)
        super().__init__(f"{self.path}:{field}", value, reason)


class RegistrationFormatError(RegistrationError):
    """The file's format is unknown, ambiguous, or not the one the caller named."""


class RegistrationCheckError(RegistrationError):
    """The transform is not a proper rigid transform, or puts the RCM implausibly far/near."""


@dataclass(frozen=True)
class RegistrationChecks:
    """Plausibility limits of a loaded registration (``config/registration.yaml``)."""

    rotation_tolerance: float = param("max |R^T R - I| entry and |det R - 1| [-]", 0.0, 0.1)
    min_distance_m: float = param("smallest plausible RCM-to-camera distance [m]", 0.0, 10.0)
    max_distance_m: float = param("largest plausible RCM-to-camera distance [m]", 0.0, 10.0)

    def __post_init__(self) -> None:
        if self.min_distance_m >= self.max_distance_m:
            raise ConfigError(
                "registration.min_distance_m", self.min_distance_m, "must be < max_distance_m"
            )

    @classmethod
    def from_yaml(cls, name: str = "registration") -> RegistrationChecks:
        return from_mapping(cls, load_yaml(name), "registration")  # type: ignore[no-any-return]


@dataclass(frozen=True)
class Registration:
    """A loaded, checked registration.

    Attributes:
        T_cam_base: (4, 4) PSM base in the camera's OpenCV optical frame.
        reference_frame: the file's reference frame (the camera frame name; ``"ECM"`` for suj).
        fmt: one of :data:`FORMATS`.
        detected_by: how the format was decided ("named by the caller", "content", "file name").
        path: the file.
        arm: the arm named in a suj entry ("" otherwise).
        distance_m: RCM-to-camera distance [m].
        rotation_error: largest deviation of the rotation block from a rotation [-].
    """

    T_cam_base: FloatArray
    reference_frame: str
    fmt: str
    detected_by: str
    path: str
    arm: str
    distance_m: float
    rotation_error: float

    def summary(self) -> str:
        """One line for the log."""
        return (
            f"registration {self.path}: format {self.fmt} ({self.detected_by}), reference frame "
            f"{self.reference_frame!r}, RCM-to-camera {self.distance_m:.4f} m, "
            f"rotation error {self.rotation_error:.1e}"
        )


def dvrk_to_opencv(T_dvrkcam_x: Any) -> FloatArray:
    """``F @ T``: a transform in the dVRK's camera frame expressed in the OpenCV optical frame.

    The same matrix converts the other way (``F`` is its own inverse).
    """
    return FLIP_XY @ as_array(T_dvrkcam_x, (4, 4), "T_dvrkcam_x")


def _parse(path: Path) -> tuple[dict[str, Any], bool]:
    """The file's JSON object, and whether it was a bare ``"base-frame": {...}`` fragment."""
    try:
        text = path.read_text()
    except OSError as err:
        raise RegistrationFormatError(path, "file", None, f"cannot read: {err}") from err
    try:
        data, fragment = json.loads(text), False
    except json.JSONDecodeError as err:
        if not text.lstrip().startswith('"base-frame"'):
            raise RegistrationFormatError(path, "file", None, f"not JSON: {err}") from err
        try:
            data, fragment = json.loads("{" + text + "}"), True
        except json.JSONDecodeError as err2:
            raise RegistrationFormatError(
                path, "file", None, f"not JSON, nor a JSON fragment: {err2}"
            ) from err2
    if not isinstance(data, dict):
        raise RegistrationFormatError(path, "file", type(data).__name__, "top level not an object")
    return data, fragment


def _decide_format(
    path: Path, data: dict[str, Any], fragment: bool, fmt: str | None
) -> tuple[str, str]:
    """(format, how it was decided); see the module docstring."""
    if "measured_cp" in data and "base-frame" in data:
        raise RegistrationFormatError(
            path, "file", sorted(data), "both measured_cp and base-frame"
        )
    if "measured_cp" in data:
        kinds = ("suj",)
    elif "base-frame" in data:
        kinds = ("opencv", "dvrk")
    else:
        raise RegistrationFormatError(
            path, "file", sorted(data), "neither 'base-frame' nor 'measured_cp': unknown format"
        )
    if fmt is not None:
        if fmt not in FORMATS:
            raise RegistrationFormatError(path, "format", fmt, f"must be one of {FORMATS}")
        if fmt not in kinds:
            raise RegistrationFormatError(
                path,
                "format",
                fmt,
                f"named by the caller, but the content is {' or '.join(kinds)}",
            )
        return fmt, "named by the caller"
    if kinds == ("suj",):
        return "suj", "content: a suj-fixed measured_cp entry"
    hinted = [k for k, rx in _NAME_HINTS.items() if rx.search(path.name)]
    if fragment:
        if hinted == ["opencv"]:
            raise RegistrationFormatError(
                path, "format", None,
                "the file name says opencv but the content is a bare \"base-frame\" fragment, "
                "which the tool writes for the dVRK format: name the format",
            )  # fmt: skip
        return "dvrk", 'content: a bare "base-frame" fragment (the tool\'s dVRK copy)'
    if len(hinted) == 1:
        return hinted[0], f"file name {path.name!r}"
    raise RegistrationFormatError(
        path, "format", None,
        "a \"base-frame\" object is either the OpenCV or the dVRK (x, y flipped) convention, "
        f"and the file name {path.name!r} names {'both' if hinted else 'neither'}: name the format",
    )  # fmt: skip


def check_transform(
    T: Any, checks: RegistrationChecks, path: str | os.PathLike[str] = "<transform>"
) -> tuple[FloatArray, float, float]:
    """Check ``T_cam_base``: (T as an array, RCM-to-camera distance [m], rotation error [-]).

    Raises:
        RegistrationCheckError: not 4x4 finite, last row not [0 0 0 1], rotation not proper,
            or the distance outside the configured range; carrying the bad value.
    """
    try:
        A = as_array(T, (4, 4), "transform")
    except InputError as err:
        raise RegistrationCheckError(path, "transform", T, str(err)) from err
    tol = checks.rotation_tolerance
    last = float(np.abs(A[3] - [0.0, 0.0, 0.0, 1.0]).max())
    if last > tol:
        raise RegistrationCheckError(path, "transform[3]", A[3].tolist(), "must be [0 0 0 1]")
    R = A[:3, :3]
    det = float(np.linalg.det(R))
    err = max(float(np.abs(R.T @ R - np.eye(3)).max()), abs(det - 1.0))
    if err > tol:
        raise RegistrationCheckError(
            path, "transform[:3,:3]", R.tolist(),
            f"not a proper rotation: deviation {err:.3g} > {tol:.3g} (det {det:.6g})",
        )  # fmt: skip
    dist = float(np.linalg.norm(A[:3, 3]))
    if not checks.min_distance_m <= dist <= checks.max_distance_m:
        raise RegistrationCheckError(
            path, "distance_m", dist,
            f"RCM-to-camera distance outside [{checks.min_distance_m}, {checks.max_distance_m}] m",
        )  # fmt: skip
    return A, dist, err


def load_registration(
    path: str | os.PathLike[str],
    fmt: str | None = None,
    *,
    ecm_local_cp: Any = None,
    checks: RegistrationChecks | None = None,
) -> Registration:
    """Load and check a registration file (see the module docstring).

    Args:
        path: the JSON file.
        fmt: ``"opencv"``, ``"dvrk"`` or ``"suj"``; ``None`` detects it (never guesses).
        ecm_local_cp: (4, 4) the ECM's ``local/measured_cp`` at registration time; required for
            ``suj`` (``np.eye(4)`` when the entry was written without an ECM), refused otherwise.
        checks: plausibility limits; default ``config/registration.yaml``.

    Returns:
        the registration with ``T_cam_base`` (PSM base in the OpenCV optical camera frame).

    Raises:
        RegistrationFormatError: unreadable, unknown or ambiguous format, or the named format does
            not fit; missing ``ecm_local_cp`` for suj.
        RegistrationCheckError: the transform fails a check.
    """
    p = Path(path)
    checks = checks or RegistrationChecks.from_yaml()
    data, fragment = _parse(p)
    kind, how = _decide_format(p, data, fragment, fmt)
    if kind == "suj":
        if ecm_local_cp is None:
            raise RegistrationFormatError(
                p, "ecm_local_cp", None,
                "a suj measured_cp is relative to the ECM base: give the ECM's local/measured_cp "
                "at registration time (identity when written without an ECM)",
            )  # fmt: skip
        try:
            T_ecm = as_transform(ecm_local_cp, "ecm_local_cp")
        except InputError as err:
            raise RegistrationCheckError(p, "ecm_local_cp", ecm_local_cp, str(err)) from err
        raw = _matrix(p, data, "measured_cp")
        T = FLIP_XY @ inverse(T_ecm) @ raw
        ref, arm = "ECM", str(data.get("name", ""))
    else:
        if ecm_local_cp is not None:
            raise RegistrationFormatError(
                p, "ecm_local_cp", "given", f"only a suj entry uses it, this is {kind}"
            )
        section = data["base-frame"]
        if not isinstance(section, dict):
            raise RegistrationFormatError(p, "base-frame", section, "must be an object")
        raw = _matrix(p, section, "transform")
        T = FLIP_XY @ raw if kind == "dvrk" else raw
        ref = section.get("reference-frame")
        if not isinstance(ref, str) or not ref:
            raise RegistrationFormatError(p, "base-frame.reference-frame", ref, "missing")
        arm = ""
    A, dist, err = check_transform(T, checks, p)
    return Registration(A, ref, kind, how, str(p), arm, dist, err)


def load_registration_params(
    path: str | os.PathLike[str],
    fmt: str,
    ecm_local_cp: Any,
    checks: RegistrationChecks | None = None,
) -> Registration:
    """:func:`load_registration` from node parameters.

    Args:
        path: the JSON file.
        fmt: ``"detect"`` or a format name.
        ecm_local_cp: 16 numbers, the ECM's ``local/measured_cp`` at registration time, row-major;
            used for a suj entry only; all zero means not given (a suj entry is then refused).
        checks: as :func:`load_registration`.
    """
    p = Path(path)
    named = None if fmt == "detect" else fmt
    data, fragment = _parse(p)
    kind, _ = _decide_format(p, data, fragment, named)
    flat = np.asarray(ecm_local_cp, dtype=float)
    T_ecm = None
    if kind == "suj" and flat.any():
        if flat.size != 16:
            raise RegistrationCheckError(p, "ecm_local_cp", ecm_local_cp, "must be 16 numbers")
        T_ecm = flat.reshape(4, 4)
    return load_registration(p, named, ecm_local_cp=T_ecm, checks=checks)


def _matrix(path: Path, data: dict[str, Any], key: str) -> FloatArray:
    if key not in data:
        raise RegistrationFormatError(path, key, None, "missing")
    try:
        return as_array(data[key], (4, 4), key)
    except InputError as err:
        raise RegistrationCheckError(path, key, data[key], str(err)) from err


def live_base_frame(T_ref_tip: Any, T_base_tip: Any) -> FloatArray:
    """``T_ref_base = measured_cp @ inverse(local/measured_cp)``: the console's current base frame.

    Assumptions (the caller's to meet):

    - ``T_ref_tip`` is ``measured_cp`` (tool tip in the console's reference frame, its
      ``frame_id``: ``ECM`` with set-up joints, or the base itself without) and ``T_base_tip`` is
      ``local/measured_cp`` (the same tool-tip frame in the arm's own base, ``PSM1_base``), taken
      from the same console cycle (equal stamps): the tip must not move between the two;
    - the console composes ``measured_cp = T_ref_base @ local/measured_cp`` with one rigid base
      transform (true for the dVRK: the SUJ / registration base frame); the result follows the ECM
      when it moves, which is what keeps goals given in the camera frame right;
    - when the reference frame is the camera in the dVRK's convention (x and y flipped from
      OpenCV), ``dvrk_to_opencv(T_ref_base)`` is ``T_cam_base``; any other reference frame needs
      its own ``T_cam_ref``.

    Raises:
        InputError: either pose is not a finite proper rigid transform.
    """
    return as_transform(T_ref_tip, "measured_cp") @ inverse(
        as_transform(T_base_tip, "local/measured_cp")
    )
