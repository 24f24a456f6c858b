r"""Synthetic stereo endoscope images of the Large Needle Driver, drawn from the TRUE joints.

The scene is a tissue-like textured plane (precomputed once per :class:`StereoRenderer`, with the
stereo disparity of its depth), the shaft and wrist links as headlight-shaded cylinders, the two
jaws, and blue painted discs at the marker positions of the tool file. Per frame: a global light
gain, optional occluder blobs and blur, and additive Gaussian sensor noise drawn from a
precomputed bank. Everything random comes from the ``rng`` passed to :meth:`render`, so a seed
fixes the frame. Drawing uses cv2 polygons and ellipses with sub-pixel coordinates; the
outlines of the tool's parts are blended by their pixels' area coverage (:class:`_EdgeBand`).

Cylinders: for an axis through ``p0`` with unit direction ``d`` and radius R, seen from the
origin, the component ``p_perp`` of ``p0`` orthogonal to ``d`` is the same for every axis point,
so the occluding contour is two straight generators at the angles
``phi = +-acos(-R / |p_perp|)`` around ``d`` (measured from ``p_perp``); the visible surface is
the arc between them through ``phi = pi``.
"""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from rcm_control.camera import CAMERA_NODE, StereoCamera, camera_section, pick
from rcm_control.config import from_mapping, load_yaml, param
from rcm_control.exceptions import ConfigError
from rcm_control.kinematics import PsmKinematics
from rcm_control.tracking.model import JAW_RADIUS, WRIST_RADIUS, ToolModel
from rcm_control.validation import as_transform

FloatArray = npt.NDArray[np.float64]
Image = npt.NDArray[np.uint8]

#: cv2 drawing with 4 fractional bits (1/16 px).
_SHIFT = 4
_SCALE = float(1 << _SHIFT)
#: Coarse grids of the tissue texture: cells per image side (low and mid frequency).
_TEXTURE_GRIDS = ((5, 1.0), (22, 0.35))
#: Share of the luminance in the texture (the rest is per-channel): keeps the hue pink.
_TEXTURE_LUMA = 0.7
#: Vessels: turning-rate std [rad/step], steps, step length [px] and darkening per channel (BGR).
_VESSEL_TURN, _VESSEL_STEPS, _VESSEL_STEP_PX = 0.35, 24, 8.0
_VESSEL_DARKEN = (0.45, 0.5, 0.2)
#: Squared normalised radius at which the vignetting reaches its full strength.
_VIGNETTE_R2 = 0.5
#: Occluder blobs get a radius scale uniform in this range.
_OCCLUDER_SCALE = (0.5, 1.0)
#: Marker brightness = gain * (base + slope * cos(normal, view)).
_MARKER_SHADE = (0.6, 0.4)
#: Margin [px] of the noise bank so that each frame takes a random crop of it.
_NOISE_MARGIN = 16
#: Half-width [px] of the band around a part's outline whose pixels get their area coverage
#: (OpenCV's fill reaches less than a pixel beyond an edge).
_BAND_PX = 1
#: Hull edges shorter than this [px] give no direction and are skipped.
_MIN_EDGE_PX = 1e-6


@dataclass(frozen=True)
class RenderConfig:
    """Look of the synthetic endoscope (the renderer part of ``config/camera.yaml``)."""

    background_seed: int = param("[-] seed of the tissue texture", 0, 2**31 - 1)
    background_depth: float = param("[m] depth of the tissue plane", 0.01, 10.0)
    tissue_bgr: tuple[float, ...] = param("[0-255] mean tissue colour, BGR", 0.0, 255.0)
    tissue_contrast: float = param("[0-255] amplitude of the tissue texture", 0.0, 128.0)
    vessel_count: int = param("[-] dark vessels on the tissue", 0, 200)
    vignetting: float = param("[-] brightness loss at the corners", 0.0, 0.9)
    lighting_variation: float = param("[-] half-range of the per-frame light gain", 0.0, 0.9)
    sensor_noise: float = param("[0-255] std of the sensor noise", 0.0, 64.0)
    noise_bank_size: int = param("[-] precomputed noise frames", 1, 64)
    shaft_bgr: tuple[float, ...] = param("[0-255] shaft colour, BGR", 0.0, 255.0)
    metal_bgr: tuple[float, ...] = param("[0-255] wrist/jaw colour, BGR", 0.0, 255.0)
    marker_bgr: tuple[float, ...] = param("[0-255] marker colour, BGR", 0.0, 255.0)
    marker_radius: float = param("[m] radius of the painted discs", 1e-5, 0.01)
    marker_min_cos: float = param("[-] min cos(normal, view) of a drawn marker", 0.0, 1.0)
    marker_jitter_px: float = param("[px] std of the random shift of each marker", 0.0, 20.0)
    shading_strips: int = param("[-] strips per shaded cylinder", 1, 64)
    ambient: float = param("[-] ambient share of the shading", 0.0, 1.0)
    near_clip: float = param("[m] near clipping distance", 1e-4, 1.0)
    blur_sigma: float = param("[px] Gaussian blur (0 = off)", 0.0, 20.0)
    occluder_count: int = param("[-] random occluder blobs (0 = off)", 0, 50)
    occluder_radius: float = param("[px] radius of the occluder blobs", 1.0, 1000.0)

    def __post_init__(self) -> None:
        for name in ("tissue_bgr", "shaft_bgr", "metal_bgr", "marker_bgr"):
            if len(getattr(self, name)) != 3:
                raise ConfigError(f"{CAMERA_NODE}.{name}", getattr(self, name), "must be 3 values")

    @classmethod
    def from_yaml(cls, path: str | os.PathLike[str] = "camera") -> RenderConfig:
        """Load from ``config/camera.yaml`` (or another file with an ``rcm_endoscope`` section).

        Raises:
            ConfigError: a missing or invalid value.
        """
        return from_mapping(cls, pick(cls, camera_section(path)), CAMERA_NODE)


#: Node section of ``config/tracker.yaml`` with the drawn tool's differences from the model.
MISMATCH_NODE = "rcm_tracker_mismatch"


@dataclass(frozen=True)
class ToolMismatch:
    """How the drawn tool differs from the tool file (``rcm_tracker_mismatch`` of tracker.yaml).

    The renderer draws the shaft ``shaft_radius_scale`` thicker (its markers on the thicker
    surface), the wrist link (the fork) ``wrist_radius_scale`` and the jaws
    ``jaw_radius_scale`` as thick as the model's, every marker moved by up to
    ``marker_shift`` along its surface in a random direction, each marker's radius drawn from
    ``marker_radius_range``, the jaw markers as thin strips (ellipses ``jaw_marker_aspect`` as
    wide), and specular streaks on every part (``specular_gain * 255 * (cos / cos_max)^
    specular_exponent`` added, cos the headlight's and cos_max its largest on the part's
    ``shading_strips`` strips: a streak along its brightest generator). ``seed`` fixes the
    random choices.
    """

    seed: int = param("[-] seed of the marker shifts and radii", 0, 2**31 - 1)
    shaft_radius_scale: float = param("[-] drawn shaft radius / model's", 0.5, 2.0)
    wrist_radius_scale: float = param("[-] drawn wrist-fork radius / model's", 0.5, 2.0)
    jaw_radius_scale: float = param("[-] drawn jaw radius / model's", 0.1, 2.0)
    marker_shift: float = param("[m] largest shift of a marker along its surface", 0.0, 0.005)
    marker_radius_range: tuple[float, ...] = param(
        "[m] range of the drawn marker radii", 1e-5, 0.01
    )
    jaw_marker_aspect: float = param("[-] width / length of the jaw markers' strips", 0.05, 1.0)
    specular_gain: float = param("[-] peak of the specular streaks (share of 255)", 0.0, 1.0)
    specular_exponent: float = param(
        "[-] exponent of the headlight cosine of the streaks", 1.0, 1e4
    )
    shading_strips: int = param("[-] strips per shaded part (resolves the streaks)", 1, 256)

    def __post_init__(self) -> None:
        lo_hi = self.marker_radius_range
        if len(lo_hi) != 2 or lo_hi[0] > lo_hi[1]:
            raise ConfigError(f"{MISMATCH_NODE}.marker_radius_range", lo_hi, "must be [low, high]")

    @classmethod
    def from_yaml(cls, path: str | os.PathLike[str] = "tracker") -> ToolMismatch:
        """Load the ``rcm_tracker_mismatch`` section."""
        return from_mapping(cls, load_yaml(path, node=MISMATCH_NODE), MISMATCH_NODE)

    def tool(self, kin: PsmKinematics) -> tuple[PsmKinematics, FloatArray, FloatArray]:
        """The drawn tool: ``(kinematics, marker radii (M,) [m], ellipse aspects (M,))``.

        The kinematics are ``kin``'s with the markers and the shaft changed.
        """
        rng = np.random.default_rng(self.seed)
        model = ToolModel(kin)
        positions = model.marker_positions.copy()
        for i, (m, n) in enumerate(zip(kin.markers, model.marker_normals, strict=True)):
            p = positions[i]
            if m.link == kin.n_out:  # on the shaft: on its thicker surface
                p[:2] *= self.shaft_radius_scale
            # a random direction in the tangent plane, a length up to marker_shift
            t = rng.normal(size=3)
            t -= (t @ n) * n
            t /= max(float(np.linalg.norm(t)), 1e-12)
            p += float(rng.uniform(0.0, self.marker_shift)) * t
        radius = None if kin.shaft is None else kin.shaft.radius * self.shaft_radius_scale
        drawn = kin.with_tool(positions, radius, f"{kin.name} (drawn)")
        radii = rng.uniform(*self.marker_radius_range, size=len(positions))
        aspect = np.where(model.marker_links > kin.n, self.jaw_marker_aspect, 1.0)
        return drawn, radii, aspect


@dataclass(frozen=True)
class _Cylinder:
    p0: FloatArray  # (3,) axis start, left camera frame [m]
    p1: FloatArray  # (3,) axis end
    radius: float
    bgr: FloatArray
    markers: list[int]  # indices of the markers painted on this part


@dataclass(frozen=True)
class _Surface:
    """One part's visible surface in one eye, ready to fill (S shading strips)."""

    hull: npt.NDArray[np.int32]  # (N, 2) [1/2**_SHIFT px] convex outline
    band: _EdgeBand  # pixels along the outline
    quads: npt.NDArray[np.int32]  # (S, 4, 2) [1/2**_SHIFT px] strip corners
    colours: list[list[float]]  # (S, 3) BGR of each strip
    cap: list[float] | None = None  # BGR of the hull under the strips (None: the middle strip's)


@dataclass(frozen=True)
class _Disc:
    """A marker's ellipse for ``cv2.ellipse`` (centre and axes in 1/2**_SHIFT px)."""

    centre: tuple[int, int]
    axes: tuple[int, int]
    angle: float  # [deg] of the first axis (the short one)
    bgr: tuple[float, float, float]


class _EdgeBand:
    """Pixels near the outline of a convex polygon, with their area coverage.

    The coverage of a pixel is ``clip(0.5 + sd, 0, 1)``, ``sd`` the signed distance [px] of its
    centre to the polygon's boundary (positive inside; the nearest edge's line), so a drawn
    outline crosses 50 % intensity on the polygon's edges: no widening, whatever OpenCV's fill
    covers. Pixels of the band farther out or in than ``_BAND_PX`` keep their fill, and so do
    those of full coverage (left out of the band: blending would not change them).

    Args:
        flat: (3P,) indices of the band's pixel channels in a flat (H, W, 3) image.
        coverage: (3P,) their coverage.
    """

    def __init__(self, flat: npt.NDArray[np.intp], coverage: FloatArray) -> None:
        self.flat, self.coverage = flat, coverage

    @classmethod
    def of_hulls(cls, shape: tuple[int, int], hulls: list[FloatArray]) -> list[_EdgeBand]:
        """The bands of convex polygons (N_i, 2) [px] in an image of ``shape`` (H, W).

        The per-vertex and per-edge steps run on all polygons at once, the per-pixel ones per
        polygon; each band is the same as that of its polygon on its own.
        """
        H, W = shape
        bands = [cls(np.zeros(0, np.intp), np.zeros(0))] * len(hulls)  # empty ones shared
        todo = [i for i, h in enumerate(hulls) if len(h) >= 3]
        if not todo:
            return bands
        sizes = [len(hulls[i]) for i in todo]
        first = np.cumsum(sizes) - sizes  # (T,) index of each polygon's first vertex
        pts = np.concatenate([hulls[i] for i in todo], dtype=np.float64)  # (N, 2)
        # (T, 2) pixel box of each band, clipped to the image (an empty box stays empty)
        lo = np.floor(np.minimum.reduceat(pts, first)) - _BAND_PX
        hi = np.ceil(np.maximum.reduceat(pts, first)) + _BAND_PX + 1
        lo, hi = (np.minimum(np.maximum(x, 0), (W, H)).astype(np.int32) for x in (lo, hi))
        local = ((pts - np.repeat(lo, sizes, axis=0)) * _SCALE).astype(np.int32)
        nxt = np.arange(1, len(pts) + 1)
        nxt[first + sizes - 1] = first  # the next vertex round each polygon
        d = pts[nxt] - pts
        length = np.hypot(d[:, 0], d[:, 1])
        keep = length > _MIN_EDGE_PX
        n_keep = np.add.reduceat(keep, first)
        a = pts[keep]  # (Nk, 2) starts of the kept edges
        normal = np.stack((-d[keep, 1], d[keep, 0])) / length[keep]  # (2, Nk)
        k_first = np.cumsum(n_keep) - n_keep
        valid = n_keep >= 3
        # a convex polygon runs one way round: one edge tells which side is inside
        centre = np.add.reduceat(pts, first) / np.array(sizes)[:, None]
        k0 = k_first[valid]
        side = np.vecdot(centre[valid] - a[k0], normal[:, k0].T)
        flip = np.zeros(len(todo), bool)
        flip[valid] = side < 0.0
        normal *= np.where(np.repeat(flip, n_keep), -1.0, 1.0)
        ok, n_keep = valid.tolist(), n_keep.tolist()
        offset = np.einsum("ki,ik->k", a, normal)  # (Nk,) of each edge line
        xys, sds, done = [], [], []
        v_ends, k_ends = (np.cumsum(n).tolist() for n in (sizes, n_keep))
        for t, (i, (x0, y0, x1, y1)) in enumerate(
            zip(todo, np.hstack((lo, hi)).tolist(), strict=True)
        ):
            if not ok[t] or x1 <= x0 or y1 <= y0:
                continue
            band = np.zeros((y1 - y0, x1 - x0), np.uint8)
            poly = local[v_ends[t] - sizes[t] : v_ends[t]]
            cv2.polylines(band, [poly], True, 255, 2 * _BAND_PX + 1, cv2.LINE_8, _SHIFT)
            found = cv2.findNonZero(band)
            if found is None:
                continue
            xy = found.reshape(-1, 2) + lo[t]
            ks = slice(k_ends[t] - n_keep[t], k_ends[t])
            # (K, P): the min runs along the long axis (a min across a short last axis is slow)
            sd = np.ascontiguousarray(normal[:, ks]).T @ xy.T
            sd -= offset[ks, None]
            xys.append(xy)
            sds.append(sd.min(axis=0))
            done.append(i)
        if not done:
            return bands
        xy = np.concatenate(xys)
        flat = xy[:, 1].astype(np.intp) * W + xy[:, 0]
        coverage = np.clip(0.5 + np.concatenate(sds), 0.0, 1.0)
        # a pixel of full coverage stays as filled: blending would give the same value
        partial = coverage < 1.0
        n_partial = np.add.reduceat(partial, np.cumsum([0] + [len(x) for x in xys[:-1]]))
        flat, coverage = flat[partial], coverage[partial]
        # per channel: one-dimensional gathers and scatters are the fast ones
        flat = (3 * flat[:, None] + np.arange(3)).ravel()
        coverage = np.repeat(coverage, 3)
        ends = (3 * np.cumsum(n_partial)).tolist()
        for i, start, end in zip(done, [0, *ends[:-1]], ends, strict=True):
            bands[i] = cls(flat[start:end], coverage[start:end])
        return bands

    def pixels(self, img: Image) -> Image:
        """The band's pixel channels (3P,) of the (H, W, 3) ``img`` (a copy)."""
        return img.reshape(-1)[self.flat]

    def blend(self, img: Image, before: Image) -> None:
        """Mix the band of the drawn ``img`` with its pixels ``before`` drawing, by coverage.

        ``img`` must be C-contiguous (the renderer's own frames are), so that its flat view
        writes through.
        """
        if len(self.flat) == 0:
            return
        flat = img.reshape(-1)
        # before + c (after - before)
        mixed = np.subtract(flat[self.flat], before, dtype=np.float64)
        mixed *= self.coverage
        mixed += before
        flat[self.flat] = np.rint(mixed, out=mixed)  # integers in [0, 255]: exact as uint8


class StereoRenderer:
    """Draws stereo frames of the tool; see the module docstring.

    Args:
        kin: the tool's kinematics (markers and shaft from the tool file).
        cam: the stereo pair.
        cfg: the look; :meth:`RenderConfig.from_yaml` by default.
        mismatch: draw a tool that differs from ``kin``'s tool file this way (None: exactly it).
    """

    def __init__(
        self,
        kin: PsmKinematics,
        cam: StereoCamera,
        cfg: RenderConfig | None = None,
        mismatch: ToolMismatch | None = None,
    ) -> None:
        self.kin, self.cam = kin, cam
        self.cfg = cfg if cfg is not None else RenderConfig.from_yaml()
        self.mismatch = mismatch
        if mismatch is None:
            self.model = ToolModel(kin)
            self._marker_radii = np.full(len(kin.markers), self.cfg.marker_radius)
            self._marker_aspect = np.ones(len(kin.markers))
        else:
            self.kin, self._marker_radii, self._marker_aspect = mismatch.tool(kin)
            self.model = ToolModel(
                self.kin,
                WRIST_RADIUS * mismatch.wrist_radius_scale,
                JAW_RADIUS * mismatch.jaw_radius_scale,
            )
            self.cfg = dataclasses.replace(self.cfg, shading_strips=mismatch.shading_strips)
        self._backgrounds = self._make_backgrounds()
        self._noise_pos, self._noise_neg = self._make_noise_bank()

    # ------------------------------------------------------------------ precomputation
    def _make_backgrounds(self) -> tuple[Image, Image]:
        cfg, cam = self.cfg, self.cam
        rng = np.random.default_rng(cfg.background_seed)
        disparity = round(cam.fx * cam.baseline / cfg.background_depth)
        H, W = cam.height, cam.width + disparity
        tex = np.zeros((H, W, 3), np.float32)
        for cells, amp in _TEXTURE_GRIDS:
            coarse = rng.normal(size=(cells, max(2, cells * W // H), 3)).astype(np.float32)
            tex += amp * cv2.resize(coarse, (W, H), interpolation=cv2.INTER_CUBIC)
        # luminance-dominated texture keeps the hue pink
        lum = tex.mean(axis=2, keepdims=True)
        tex = _TEXTURE_LUMA * lum + (1.0 - _TEXTURE_LUMA) * tex
        img = np.asarray(cfg.tissue_bgr, np.float32) + cfg.tissue_contrast * tex
        vessels = np.zeros((H, W), np.uint8)
        for _ in range(cfg.vessel_count):
            steps = rng.normal(0.0, _VESSEL_TURN, size=_VESSEL_STEPS).cumsum()  # smooth turns
            heading = rng.uniform(0.0, 2.0 * math.pi) + steps
            direction = np.column_stack((np.cos(heading), np.sin(heading)))
            pts = np.cumsum(_VESSEL_STEP_PX * direction, axis=0)
            pts += rng.uniform((0, 0), (W, H))
            cv2.polylines(vessels, [pts.astype(np.int32)], False, 255, int(rng.integers(1, 4)))
        v = cv2.GaussianBlur(vessels, (5, 5), 0).astype(np.float32)[..., None] / 255.0
        img = img * (1.0 - v * np.array(_VESSEL_DARKEN, np.float32))  # dark red vessels
        yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
        r2 = ((xx - cam.cx) / cam.width) ** 2 + ((yy - cam.cy) / cam.height) ** 2
        img *= (1.0 - cfg.vignetting * np.minimum(r2 / _VIGNETTE_R2, 1.0))[..., None]
        tex_u8 = np.clip(img, 0, 255).astype(np.uint8)
        left = np.ascontiguousarray(tex_u8[:, : cam.width])
        right = np.ascontiguousarray(tex_u8[:, disparity : disparity + cam.width])
        return left, right

    def _make_noise_bank(self) -> tuple[Image, Image]:
        cfg, cam = self.cfg, self.cam
        rng = np.random.default_rng(cfg.background_seed + 1)
        shape = (cfg.noise_bank_size, cam.height + _NOISE_MARGIN, cam.width + _NOISE_MARGIN, 3)
        n = rng.normal(0.0, cfg.sensor_noise, size=shape).astype(np.float32)
        return (
            np.clip(n, 0, 255).astype(np.uint8),
            np.clip(-n, 0, 255).astype(np.uint8),
        )

    # ------------------------------------------------------------------ public
    def render(
        self,
        q_true: Any,
        jaw_true: float,
        T_c_b_true: Any,
        rng: np.random.Generator,
        *,
        tool_visible: bool = True,
    ) -> tuple[Image, Image]:
        """Render one stereo frame.

        Args:
            q_true: (n,) true joint values.
            jaw_true: true jaw angle [rad].
            T_c_b_true: (4, 4) true pose of the PSM base in the left camera frame.
            rng: source of every random choice of this frame.
            tool_visible: False draws the scene without the tool (total occlusion).

        Returns:
            ``(left, right)``: (H, W, 3) uint8 BGR images.

        Raises:
            ShapeError, NonFiniteError, InputError: bad joints or transform.
        """
        q = self.kin.check_q(q_true, "q_true")
        jaw = float(jaw_true)
        if not math.isfinite(jaw):
            raise ConfigError("jaw_true", jaw_true, "must be finite")
        T_c_b = as_transform(T_c_b_true, "T_c_b_true")
        cfg = self.cfg
        gain = 1.0 + cfg.lighting_variation * float(rng.uniform(-1.0, 1.0))
        parts: list[_Cylinder] = []
        P_m = n_m = np.zeros((0, 3))
        hidden = np.zeros((2, 0), dtype=bool)
        if tool_visible:
            parts, P_m, n_m, hidden = self._scene(q, jaw, T_c_b)
        jitter = rng.normal(0.0, cfg.marker_jitter_px, size=(2, len(P_m), 2))
        occluders = [
            (rng.uniform((0, 0), (self.cam.width, self.cam.height)), rng.uniform(*_OCCLUDER_SCALE))
            for _ in range(cfg.occluder_count)
        ]
        offsets = (0.0, self.cam.baseline)
        eyes = np.array([[x, 0.0, 0.0] for x in offsets])
        if parts:
            order = self._far_to_near(parts, eyes)
            surfaces = self._surfaces(parts, eyes, gain)
            discs = self._discs(P_m, n_m, hidden, eyes, jitter, gain)
        out = []
        for e, (offset, bg) in enumerate(zip(offsets, self._backgrounds, strict=True)):
            img = cv2.convertScaleAbs(bg, alpha=gain)
            if parts:
                self._draw_tool(img, parts, order[e], surfaces[e], discs[e])
            for centre, scale in occluders:
                c = (
                    centre - np.array([self.cam.fx * offset / cfg.background_depth, 0.0])
                ) * _SCALE
                r = round(cfg.occluder_radius * scale * _SCALE)
                colour = tuple(float(x) * gain for x in cfg.tissue_bgr)
                cv2.circle(img, tuple(int(x) for x in c), r, colour, -1, cv2.LINE_AA, _SHIFT)
            if cfg.blur_sigma > 0.0:
                img = cv2.GaussianBlur(img, (0, 0), cfg.blur_sigma)
            if cfg.sensor_noise > 0.0:
                k = int(rng.integers(cfg.noise_bank_size))
                oy, ox = (int(x) for x in rng.integers(_NOISE_MARGIN, size=2))
                sl = (k, slice(oy, oy + self.cam.height), slice(ox, ox + self.cam.width))
                cv2.add(img, self._noise_pos[sl], dst=img)
                cv2.subtract(img, self._noise_neg[sl], dst=img)
            out.append(img)
        return out[0], out[1]

    def visible_markers(
        self, q_true: Any, jaw_true: float, T_c_b_true: Any, eye: int = 0
    ) -> FloatArray:
        """The markers that :meth:`render` draws in one eye, and their (M, 3) camera points.

        Args:
            q_true: (n,) true joint values.
            jaw_true: true jaw angle [rad].
            T_c_b_true: (4, 4) true pose of the PSM base in the left camera frame.
            eye: 0 = the left image, 1 = the right one.

        Returns:
            (M, 4): columns 0..2 the marker centres in the left camera frame [m], column 3 is 1.0
            for a marker drawn in that eye, else 0.0.
        """
        q = self.kin.check_q(q_true, "q_true")
        T_c_b = as_transform(T_c_b_true, "T_c_b_true")
        _, P_m, n_m, hidden = self._scene(q, float(jaw_true), T_c_b)
        if eye not in (0, 1):
            raise ConfigError("eye", eye, "must be 0 (left) or 1 (right)")
        vis = self._marker_visible(P_m, n_m, hidden[eye], (0.0, self.cam.baseline)[eye])
        return np.column_stack((P_m, vis.astype(np.float64)))

    # ------------------------------------------------------------------ geometry
    def _scene(
        self, q: FloatArray, jaw: float, T_c_b: FloatArray
    ) -> tuple[list[_Cylinder], FloatArray, FloatArray, FloatArray]:
        """Parts to draw, marker points and normals (M, 3), and the hidden mask (2, M) per eye."""
        kin, model, cfg = self.kin, self.model, self.cfg
        T_c_nb = (T_c_b @ kin.nb_pose(q))[None]
        frames = model.in_view_frames(q[None, kin.n_out :], np.array([jaw]))
        pts, nrm = model.markers_in(T_c_nb, frames)
        P_m, n_m = pts[0], nrm[0]
        links = model.marker_links
        n, nb = kin.n, kin.n_out

        def on(*ls: int) -> list[int]:
            return [i for i in range(model.n_markers) if links[i] in ls]

        metal, shaft_bgr = np.array(cfg.metal_bgr), np.array(cfg.shaft_bgr)
        cyl = model.cylinders(T_c_nb, frames)
        (s0, s1, R), (y0, y1, ry) = cyl[0], cyl[1]
        T = T_c_nb[0] @ frames[nb][0]
        stop = T[:3, :3] @ np.array([0.0, 0.0, model.shaft_stop]) + T[:3, 3]
        parts = [
            _Cylinder(s0[0], stop, R, shaft_bgr, []),
            _Cylinder(stop, s1[0], R, metal, on(nb)),
            _Cylinder(y0[0], y1[0], ry, metal, on(n)),
        ]
        rest = cyl[2:]
        if n - nb >= 2:
            (w0, w1, rw), rest = rest[0], rest[1:]
            parts.append(_Cylinder(w0[0], w1[0], rw, metal, on(nb + 1)))
        for j, (j0, j1, rj) in zip((n + 1, n + 2), rest, strict=True):
            parts.append(_Cylinder(j0[0], j1[0], rj, metal, on(j)))
        eyes = np.array([[0.0, 0.0, 0.0], [self.cam.baseline, 0.0, 0.0]])
        hidden = model.hidden(pts, T_c_nb, frames, eyes, parts=cyl)[:, 0]
        return parts, P_m, n_m, hidden

    def _marker_visible(
        self, P_m: FloatArray, n_m: FloatArray, hidden: FloatArray, offset: float
    ) -> FloatArray:
        """Front-facing, in front of the camera, and not hidden by a part of the tool."""
        view = np.array([offset, 0.0, 0.0]) - P_m
        cosv = np.einsum("mi,mi->m", n_m, view) / np.linalg.norm(view, axis=1)
        return (cosv > self.cfg.marker_min_cos) & (P_m[:, 2] > self.cfg.near_clip) & ~hidden

    # ------------------------------------------------------------------ drawing
    def _surfaces(
        self, parts: list[_Cylinder], eyes: FloatArray, gain: float
    ) -> list[list[_Surface | None]]:
        """The visible surfaces ``[eye][part]`` of the K parts seen from the E eyes (E, 3).

        Per part and eye the same arithmetic as a part on its own (the pixels do not depend on
        the batch): the axis clipped at the near plane, the contour angles ``phi0`` (module
        docstring), the strip corners on both end rings projected, and the headlight shading
        of the strip centres.
        """
        cfg, S = self.cfg, self.cfg.shading_strips
        near, amb = cfg.near_clip, cfg.ambient
        radius = np.array([c.radius for c in parts])  # (K,)
        p0 = np.array([c.p0 for c in parts])[None] - eyes[:, None]  # (E, K, 3) eye frames
        p1 = np.array([c.p1 for c in parts])[None] - eyes[:, None]
        behind0, behind1 = p0[..., 2] < near, p1[..., 2] < near
        drawn = ~(behind0 & behind1)
        for e, k in zip(*np.nonzero(drawn & (behind0 | behind1)), strict=True):
            a, b = p0[e, k], p1[e, k]  # clip the axis at the near plane
            s = (near - a[2]) / (b[2] - a[2])
            (p0 if behind0[e, k] else p1)[e, k] = a + s * (b - a)
        with np.errstate(divide="ignore", invalid="ignore"):  # parts not drawn give NaN
            length = _norms_dot(p1 - p0)
            d = (p1 - p0) / length[..., None]
            perp = p0 - np.vecdot(p0, d)[..., None] * d
            dist = _norms_dot(perp)
            drawn &= ~(length <= 0.0) & ~(dist <= radius)  # not looking down the axis
            u = perp / dist[..., None]
            v = _cross(d, u)
            # acos of the math module (numpy's may differ in the last bit); a part not drawn
            # gets a dummy 0
            cos_phi0 = (-radius / dist).tolist()
            phi0 = np.array(
                [
                    [math.acos(c) if ok else 0.0 for c, ok in zip(row, ok_row, strict=True)]
                    for row, ok_row in zip(cos_phi0, drawn.tolist(), strict=True)
                ]
            )
            # (E, K, S+1) from phi0 to 2 pi - phi0 with np.linspace's arithmetic
            phi1 = 2.0 * math.pi - phi0
            phis = np.arange(S + 1.0) * ((phi1 - phi0) / S)[..., None] + phi0[..., None]
            phis[..., -1] = phi1
            normals = (
                np.cos(phis)[..., None] * u[..., None, :]
                + np.sin(phis)[..., None] * v[..., None, :]
            )  # (E, K, S+1, 3)
            r = radius[:, None, None]
            rings = self.cam.project_eye(
                np.stack((p0[..., None, :] + r * normals, p1[..., None, :] + r * normals), axis=2)
            )  # (E, K, 2, S+1, 2) [px]
            drawn &= np.isfinite(rings).all(axis=(2, 3, 4))
            nm = 0.5 * (normals[..., :-1, :] + normals[..., 1:, :])  # (E, K, S, 3) strip centres
            mid = 0.5 * (p0 + p1)[..., None, :] + r * nm
            lam = np.maximum(
                0.0,
                -np.einsum("...i,...i->...", nm, mid) / (_norms_sum(nm) * _norms_sum(mid)),
            )
            bgr = np.array([c.bgr for c in parts]) * gain  # (K, 3)
            shade = bgr[:, None] * (amb + (1.0 - amb) * lam)[..., None]
            caps = None
            mm = self.mismatch
            if mm is not None and mm.specular_gain > 0.0:
                # streaks of real (brushed) metal along each part's brightest generator
                rel = lam / np.maximum(lam.max(axis=-1, keepdims=True), 1e-12)
                streak = 255.0 * mm.specular_gain * gain * rel**mm.specular_exponent
                caps = np.minimum(shade[..., shade.shape[-2] // 2, :], 255).tolist()
                shade = shade + streak[..., None]
            colours = np.minimum(np.maximum(shade, 0), 255)
            ring0, ring1 = rings[:, :, 0], rings[:, :, 1]
            quads = np.stack(
                (ring0[..., :-1, :], ring0[..., 1:, :], ring1[..., 1:, :], ring1[..., :-1, :]),
                axis=-2,
            )  # (E, K, S, 4, 2)
            quads = (quads * _SCALE).astype(np.int32)
        outline = rings.reshape(*rings.shape[:2], -1, 2).astype(np.float32)
        pairs = list(zip(*np.nonzero(drawn), strict=True))
        hulls = [cv2.convexHull(outline[e, k])[:, 0] for e, k in pairs]
        bands = _EdgeBand.of_hulls((self.cam.height, self.cam.width), hulls)
        cuts = np.cumsum([len(h) for h in hulls[:-1]], dtype=np.intp)
        fills = np.split((np.concatenate(hulls) * _SCALE).astype(np.int32), cuts) if hulls else []
        bgr_strips = colours.tolist()
        surfaces: list[list[_Surface | None]] = [[None] * len(parts) for _ in eyes]
        for (e, k), fill, band in zip(pairs, fills, bands, strict=True):
            cap = None if caps is None else caps[e][k]
            surfaces[e][k] = _Surface(fill, band, quads[e, k], bgr_strips[e][k], cap)
        return surfaces

    def _discs(
        self,
        P_m: FloatArray,
        n_m: FloatArray,
        hidden: FloatArray,
        eyes: FloatArray,
        jitter: FloatArray,
        gain: float,
    ) -> list[list[_Disc | None]]:
        """The ellipses ``[eye][marker]`` of the M markers seen from the E eyes (None: not drawn).

        Args:
            P_m: (M, 3) marker centres [m] in the left camera frame.
            n_m: (M, 3) their unit outward normals.
            hidden: (E, M) markers hidden by a part of the tool in each eye.
            eyes: (E, 3) eye positions [m] in the left camera frame (on its x axis).
            jitter: (E, M, 2) shift of each marker [px].
            gain: the frame's light gain.
        """
        cam, cfg = self.cam, self.cfg
        vis = [
            self._marker_visible(P_m, n_m, h, x).tolist()
            for h, x in zip(hidden, eyes[:, 0], strict=True)
        ]
        if not any(any(v) for v in vis):
            return [[None] * len(v) for v in vis]
        with np.errstate(divide="ignore", invalid="ignore"):  # markers not drawn may give NaN
            P = P_m[None] - eyes[:, None]  # (E, M, 3) eye frames
            uv = (cam.project_eye(P) + jitter).tolist()
            Z = P[..., 2]
            r_px = (self._marker_radii[None] * cam.fx / Z).tolist()
            aspect = self._marker_aspect.tolist()
            cosv = np.vecdot(n_m, -P / _norms_dot(P)[..., None]).tolist()
            # the disc's normal projected into the image gives the direction of its short axis
            n_img = n_m[:, :2] - n_m[:, 2:] * P[..., :2] / Z[..., None]
            tilted = (np.vecdot(n_img, n_img) > 0.0).tolist()
            n_img = n_img.tolist()
        discs: list[list[_Disc | None]] = [[None] * len(v) for v in vis]
        for e, vis_e in enumerate(vis):
            for i in (i for i, shown in enumerate(vis_e) if shown):
                nx, ny = n_img[e][i]
                angle = math.degrees(math.atan2(ny, nx)) if tilted[e][i] else 0.0
                shade = _MARKER_SHADE[0] + _MARKER_SHADE[1] * cosv[e][i]
                colour = tuple(float(x) * gain * shade for x in cfg.marker_bgr)
                centre = (round(uv[e][i][0] * _SCALE), round(uv[e][i][1] * _SCALE))
                r = r_px[e][i]
                # a strip (aspect < 1) is thin across the ellipse's short axis
                axes = (
                    max(1, round(r * cosv[e][i] * aspect[i] * _SCALE)),
                    max(1, round(r * _SCALE)),
                )
                discs[e][i] = _Disc(centre, axes, angle, colour)
        return discs

    @staticmethod
    def _far_to_near(parts: list[_Cylinder], eyes: FloatArray) -> list[list[int]]:
        """Drawing order ``[eye]`` of the parts: by decreasing distance of their axis centres."""
        mids = 0.5 * (np.array([c.p0 for c in parts]) + np.array([c.p1 for c in parts]))
        dist = (-_norms_dot(mids[None] - eyes[:, None])).tolist()  # (E, K)
        return [sorted(range(len(parts)), key=d.__getitem__) for d in dist]

    def _draw_tool(
        self,
        img: Image,
        parts: list[_Cylinder],
        order: list[int],
        surfaces: list[_Surface | None],
        discs: list[_Disc | None],
    ) -> None:
        """Draw the parts in ``order`` and their drawn markers into the image of one eye."""
        for k in order:
            surface = surfaces[k]
            if surface is not None:
                self._draw_cylinder(img, surface)
            for disc in (discs[i] for i in parts[k].markers):
                if disc is not None:
                    self._draw_marker(img, disc)

    @staticmethod
    def _draw_marker(img: Image, disc: _Disc) -> None:
        """Fill one marker's anti-aliased ellipse."""
        cv2.ellipse(
            img, disc.centre, disc.axes, disc.angle, 0, 360, disc.bgr, -1, cv2.LINE_AA, _SHIFT
        )

    @staticmethod
    def _draw_cylinder(img: Image, surface: _Surface) -> None:
        """Fill one part: its hull, then the shaded strips, then blend the outline's band."""
        colours = surface.colours
        saved = surface.band.pixels(img)
        # the hull first (the end cap a strip union may leave open), then the shaded strips;
        # both cover every pixel they touch, so the edge band is blended back by coverage
        cap = surface.cap if surface.cap is not None else colours[len(colours) // 2]
        cv2.fillConvexPoly(img, surface.hull, cap, cv2.LINE_8, _SHIFT)
        for quad, colour in zip(surface.quads, colours, strict=True):
            cv2.fillConvexPoly(img, quad, colour, cv2.LINE_8, _SHIFT)
        surface.band.blend(img, saved)


def _norms_sum(x: FloatArray) -> FloatArray:
    """Euclidean norms (...) of vectors (..., 3), as ``np.linalg.norm(x, axis=-1)`` has them.

    (A sum of squares; the norm of a single vector is a BLAS dot: see :func:`_norms_dot`.)
    """
    return np.sqrt(np.add.reduce(x * x, axis=-1))


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """Cross products (..., 3) of vectors (..., 3), as ``np.cross`` computes them."""
    i, j = [1, 2, 0], [2, 0, 1]
    return a[..., i] * b[..., j] - a[..., j] * b[..., i]


def _norms_dot(x: FloatArray) -> FloatArray:
    """Euclidean norms (...) of vectors (..., 3), as ``np.linalg.norm`` of a single vector.

    (The square root of a BLAS dot, which may differ in the last bit from :func:`_norms_sum`.)
    """
    return np.sqrt(np.vecdot(x, x))


def draw_overlay(
    img: Image,
    predicted: FloatArray,
    detected: FloatArray,
    lines: FloatArray,
    *,
    colour_model: tuple[int, int, int] = (0, 255, 0),
    colour_detected: tuple[int, int, int] = (0, 255, 255),
) -> Image:
    """Copy of ``img`` with projected model markers (circles), detections (crosses) and lines.

    Args:
        img: (H, W, 3) BGR image.
        predicted: (K, 2) projected model markers [px].
        detected: (J, 2) detected centroids [px].
        lines: (L, 2) ``(rho, theta)`` predicted shaft contours.
        colour_model: BGR of the model overlay.
        colour_detected: BGR of the detections.
    """
    out = img.copy()
    span = 2 * (img.shape[0] + img.shape[1])
    for rho, theta in lines:
        c, s = math.cos(theta), math.sin(theta)
        x0, y0 = c * rho, s * rho
        p1 = (round(x0 - span * s), round(y0 + span * c))
        p2 = (round(x0 + span * s), round(y0 - span * c))
        cv2.line(out, p1, p2, colour_model, 1, cv2.LINE_AA)
    for u, v in predicted:
        cv2.circle(out, (round(u), round(v)), 6, colour_model, 1, cv2.LINE_AA)
    for u, v in detected:
        cv2.drawMarker(out, (round(u), round(v)), colour_detected, cv2.MARKER_CROSS, 8, 1)
    return out


def write_png(path: str | os.PathLike[str], img: Image) -> None:
    """Write a BGR image as PNG.

    Raises:
        ConfigError: the file cannot be written.
    """
    if not cv2.imwrite(str(path), img):
        raise ConfigError("png path", str(path), "cannot be written")


def limit_cv_threads(n: int) -> None:
    """Let OpenCV use at most ``n`` threads (1 = measure on one core)."""
    cv2.setNumThreads(int(n))
