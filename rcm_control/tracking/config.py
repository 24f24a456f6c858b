"""Configuration of the lumped-error tracker: one typed group per part of the tracker.

Each group is a section of ``rcm_tracker: ros__parameters:`` in ``config/tracker.yaml`` (units
there); :class:`TrackerConfig` composes them. The marker discs' radius and visibility angle are
the tool's paint, read from the camera/tool side (:class:`rcm_control.camera.MarkerGeometry`).
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field

from rcm_control.config import from_mapping, group, load_yaml, param
from rcm_control.exceptions import ConfigError
from rcm_control.lumped_bound import LumpedBoundConfig

#: Node section of ``config/tracker.yaml``.
TRACKER_NODE = "rcm_tracker"


def _odd(where: str, name: str, value: int) -> None:
    if value % 2 == 0:
        raise ConfigError(f"{where}.{name}", value, "must be odd")


@dataclass(frozen=True)
class DetectionConfig:
    """Feature detection: marker blobs, shaft-edge lines, the metal mask of the jaw silhouettes."""

    marker_hsv_lower: tuple[int, ...] = param("[H,S,V] lower HSV bound of strong paint", 0, 255)
    marker_hsv_upper: tuple[int, ...] = param("[H,S,V] upper HSV bound of the paint", 0, 255)
    marker_weak_lower: tuple[int, ...] = param("[H,S,V] lower HSV bound of weak paint", 0, 255)
    marker_open_kernel: int = param("[px] opening kernel side (odd)", 1, 31)
    marker_highlight_lower: tuple[int, ...] = param(
        "[H,S,V] lower HSV bound of a specular highlight that joins nearby paint", 0, 255
    )
    marker_highlight_upper: tuple[int, ...] = param(
        "[H,S,V] upper HSV bound of a specular highlight", 0, 255
    )
    marker_highlight_reach: int = param(
        "[px] half-side of the closing of the paint inside which highlights join it", 0, 50
    )
    marker_min_area: float = param("[px^2] smallest blob", 0.0, 1e6)
    marker_max_area: float = param("[px^2] largest blob", 1.0, 1e7)
    marker_fragment_ratio: float = param(
        "[-] a blob at most this share of a nearby one's area is a fragment of it", 0.0, 1.0
    )
    marker_fragment_gap: float = param(
        "[-] fragments lie within this many equivalent radii of the larger blob", 0.0, 10.0
    )
    marker_window_margin: float = param(
        "[px] while tracking, markers are searched this far around the predicted ones", 0.0, 1e4
    )
    line_downscale: int = param("[-] integer downscale of the line-detection image", 1, 8)
    line_blur_kernel: int = param("[px] Gaussian blur kernel (odd)", 1, 63)
    line_canny_low: float = param("[-] Canny low threshold", 0.0, 1000.0)
    line_canny_high: float = param("[-] Canny high threshold", 0.0, 1000.0)
    line_mask_dilate: int = param("[px] dilation of the Otsu mask", 1, 63)
    line_hough_rho: float = param("[px] Hough rho resolution", 0.1, 20.0)
    line_hough_theta: float = param("[rad] Hough theta resolution", 1e-4, 0.5)
    line_hough_threshold: int = param("[votes] Hough threshold", 1, 100000)
    line_max_count: int = param("[-] lines kept per image", 0, 64)
    line_merge_rho: float = param("[px] rho distance of merged lines", 0.0, 1000.0)
    line_merge_theta: float = param("[rad] theta distance of merged lines", 0.0, 3.2)
    line_window_margin: float = param(
        "[px] while tracking, lines are searched this far around the predicted shaft", 0.0, 1e4
    )
    line_theta_window: float = param(
        "[rad] Hough search around predicted lines (>= pi/2 = all)", 0.0, 3.2
    )
    metal_chroma_ramp: tuple[float, ...] = param(
        "[0-255] chroma (max - min of B, G, R) at which the metalness is 1 and 0", 0.0, 255.0
    )
    metal_value_ramp: tuple[float, ...] = param(
        "[0-255] value (max of B, G, R) at which the metalness is 0 and 1", 0.0, 255.0
    )
    silhouette_open_kernel: int = param("[px] opening kernel side of the metal mask (odd)", 1, 31)
    silhouette_window_margin: float = param("[px] window around the predicted jaws", 0.0, 1e3)
    silhouette_max_distance: float = param("[px] truncation of the boundary distance", 0.1, 1e3)

    def __post_init__(self) -> None:
        w = f"{TRACKER_NODE}.detection"
        lower, upper = self.marker_hsv_lower, self.marker_hsv_upper
        weak = self.marker_weak_lower
        for name in (
            "marker_hsv_lower",
            "marker_hsv_upper",
            "marker_weak_lower",
            "marker_highlight_lower",
            "marker_highlight_upper",
        ):
            if len(getattr(self, name)) != 3:
                raise ConfigError(f"{w}.{name}", getattr(self, name), "must have 3 values")
        if any(lo > hi for lo, hi in zip(lower, upper, strict=True)):
            raise ConfigError(f"{w}.marker_hsv_lower", lower, "must be <= upper")
        hl_lo, hl_hi = self.marker_highlight_lower, self.marker_highlight_upper
        if any(lo > hi for lo, hi in zip(hl_lo, hl_hi, strict=True)):
            raise ConfigError(f"{w}.marker_highlight_lower", hl_lo, "must be <= upper")
        if any(lo > hi for lo, hi in zip(weak, lower, strict=True)):
            raise ConfigError(f"{w}.marker_weak_lower", weak, "must be <= marker_hsv_lower")
        for name in ("metal_chroma_ramp", "metal_value_ramp"):
            ramp = getattr(self, name)
            if len(ramp) != 2 or ramp[0] >= ramp[1]:
                raise ConfigError(f"{w}.{name}", ramp, "must be two values, the first smaller")
        for name in (
            "marker_open_kernel",
            "line_blur_kernel",
            "silhouette_open_kernel",
        ):
            _odd(w, name, getattr(self, name))
        if self.marker_min_area >= self.marker_max_area:
            raise ConfigError(f"{w}.marker_min_area", self.marker_min_area, "must be < max area")
        if self.line_canny_low > self.line_canny_high:
            raise ConfigError(f"{w}.line_canny_low", self.line_canny_low, "must be <= high")


@dataclass(frozen=True)
class LikelihoodConfig:
    """The weight of a state: markers, shaft lines, jaw outlines (Richter's sum form)."""

    point_gamma: float = param("[1/px] point likelihood gamma", 1e-6, 100.0)
    point_gate: float = param("[px] point association gate tau", 0.1, 1e4)
    image_margin: float = param("[px] expected markers lie this far inside the image", 0.0, 1e3)
    marker_merge_margin: float = param(
        "[px] gap below which two marker discs merge", -100.0, 100.0
    )
    marker_merge_margin_observed: float = param(
        "[px] gap below which two marker discs merge when the frame shows one blob", -100.0, 100.0
    )
    marker_merge_tolerance: float = param(
        "[px] two detections offset as two discs are, within this, are those discs", 0.0, 100.0
    )
    line_gamma_rho: float = param("[1/px] line likelihood gamma_rho", 0.0, 100.0)
    line_gamma_theta: float = param("[1/rad] line likelihood gamma_theta", 0.0, 1000.0)
    line_gate_rho: float = param("[px] line gate rho_th", 0.0, 1e4)
    line_gate_theta: float = param("[rad] line gate theta_th", 0.0, 3.2)
    occlusion_per_state: bool = param(
        "[-] each particle's own marker occlusion test (false: the particles' mean's, once)"
    )
    use_silhouette: bool = param("[-] add the jaw-silhouette likelihood")
    silhouette_fractions: tuple[float, ...] = param(
        "[-] outline samples along each jaw, fractions of its length", 0.0, 1.0
    )
    silhouette_gamma: float = param("[1/px] jaw-silhouette likelihood gamma", 0.0, 100.0)
    silhouette_covered_distance: float = param(
        "[px] score of an outline point inside another part's image", 0.0, 1e3
    )
    log_likelihood_scale: float = param("[-] exponent on the likelihood", 1e-3, 1e3)

    def __post_init__(self) -> None:
        if not self.silhouette_fractions:
            raise ConfigError(
                f"{TRACKER_NODE}.likelihood.silhouette_fractions", (), "needs at least one value"
            )


@dataclass(frozen=True)
class ParticleFilterConfig:
    """Particles: count, resampling, initial spread, motion model, sensor resetting."""

    num_particles: int = param("[-] particle count", 2, 100000)
    resample_threshold: float = param("[-] resample when N_eff < this * N", 0.0, 1.0)
    init_sigma_translation: float = param("[m] initial spread, translation", 0.0, 1.0)
    init_sigma_rotation: float = param("[rad] initial spread, rotation", 0.0, 3.2)
    init_sigma_joint: float = param("[rad] initial spread, wrist corrections", 0.0, 3.2)
    init_sigma_jaw: float = param("[rad] initial spread, jaw correction", 0.0, 3.2)
    sigma_translation_rate: float = param("[m/sqrt(s)] random walk, translation", 0.0, 1.0)
    sigma_rotation_rate: float = param("[rad/sqrt(s)] random walk, rotation", 0.0, 3.2)
    sigma_joint_rate: float = param("[rad/sqrt(s)] random walk, wrist corrections", 0.0, 3.2)
    sigma_jaw_rate: float = param("[rad/sqrt(s)] random walk, jaw correction", 0.0, 3.2)
    joint_noise_factor: float = param("[-] sigma_j = factor * |dq_j|, out-of-view", 0.0, 10.0)
    motion_translation_gain: tuple[float, ...] = param(
        "[m/rad or m/m] translation noise per |dq_j|, out-of-view joints", 0.0, 10.0
    )
    motion_rotation_gain: tuple[float, ...] = param(
        "[rad/rad or rad/m] rotation noise about the RCM per |dq_j|, out-of-view joints",
        0.0,
        10.0,
    )
    max_dt: float = param("[s] longest gap used by the random walk", 1e-4, 100.0)
    reset_fraction: float = param("[-] share of particles redrawn at the fit (0 = off)", 0.0, 1.0)
    reset_iterations: int = param("[-] Gauss-Newton steps of the sensor reset", 1, 100)
    reset_sigma_translation: float = param("[m] spread of the redrawn particles", 0.0, 1.0)
    reset_sigma_rotation: float = param("[rad] spread of the redrawn particles", 0.0, 3.2)
    reset_sigma_joint: float = param("[rad] spread of their corrections", 0.0, 3.2)
    explore_window: float = param("[s] start-up exploration after an initialisation", 0.0, 1e3)
    explore_fraction: float = param("[-] share of the redrawn particles exploring", 0.0, 1.0)
    explore_sigma_joint: float = param("[rad] their spread of the corrections", 0.0, 3.2)


@dataclass(frozen=True)
class OutputFilterConfig:
    """The iterated Kalman filter beside the particles whose state is the estimate."""

    enabled: bool = param("[-] the output filter gives the estimate (else the particles' mean)")
    iterations: int = param("[-] Gauss-Newton steps of its update", 1, 50)
    sigma_translation: float = param("[m] its initial std of the link-n_b position", 1e-9, 1.0)
    sigma_rotation: float = param("[rad] its initial std of the link-n_b rotation", 1e-9, 3.2)
    pixel_sigma: float = param(
        "[px] std of its update's unit residual (a marker coordinate)", 1e-3, 100.0
    )
    outline_sigma: float = param(
        "[px] std of a jaw-outline point's boundary offset in its update", 1e-3, 100.0
    )
    huber: float = param("[px] Huber threshold of its update's residuals", 1e-3, 1e3)
    gate: float = param(
        "[-] squared Mahalanobis distance to the particles' mean that restarts it", 0.0, 1e9
    )
    walk_scale: float = param(
        "[-] its lumped random walk over the particles' while the drift model is inactive",
        1.0,
        1e3,
    )
    cover_margin: float = param(
        "[px] its fit counts an outline point covered this far inside another part", 0.0, 50.0
    )
    search_step: float = param("[px] step of its outline fit's boundary search", 0.05, 5.0)


@dataclass(frozen=True)
class DriftConfig:
    """The drift model (:class:`rcm_control.tracking.drift.DriftModel`)."""

    enabled: bool = param("[-] predict E's drift from estimated out-of-view joint errors")
    prior_sigma: tuple[float, ...] = param(
        "[rad or m] prior std of each out-of-view joint error (0 = not estimated)", 0.0, 10.0
    )
    sample_period: float = param("[s] time between two drift-fit samples", 0.0, 100.0)
    window: float = param("[s] drift-fit window", 0.1, 1e5)
    refit_period: float = param("[s] time between two drift fits", 0.0, 1e3)
    iterations: int = param("[-] Gauss-Newton steps per drift fit", 1, 100)
    min_samples: int = param("[-] fewest samples of a drift fit", 2, 100000)
    sigma_translation: float = param("[m] std of a drift sample, position", 1e-7, 1.0)
    sigma_rotation: float = param("[rad] std of a drift sample, orientation", 1e-7, 3.2)
    huber: float = param("[-] Huber threshold of the whitened drift residuals", 0.01, 1e3)
    noise_floor: float = param("[-] smallest scale of the motion noise gains", 0.0, 1.0)


@dataclass(frozen=True)
class FitConfig:
    """The Gauss-Newton fit of the features (initialisation, sensor reset, output filter)."""

    iterations: int = param("[-] Gauss-Newton steps of a full refinement", 0, 100)
    gate: float = param("[px] association gate of the refinement", 0.1, 1e3)
    huber: float = param("[px] Huber threshold of the refinement residuals", 0.01, 1e3)
    correction_prior_sigma: float = param(
        "[rad] prior std of the corrections (refinement)", 1e-4, 3.2
    )
    marker_min_cos: float = param(
        "[-] visibility threshold of a model marker in the fits", 0.0, 1.0
    )
    relinearise_px: float = param(
        "[px] steps that move every predicted feature less than this keep the linearisation",
        0.0,
        100.0,
    )


@dataclass(frozen=True)
class InitialisationConfig:
    """Pose hypotheses from stereo-triangulated markers and shaft lines, and their refinement."""

    stereo_row_tolerance: float = param("[px] stereo row gap of matched blobs", 0.0, 100.0)
    min_depth: float = param("[m] nearest triangulated marker", 0.0, 10.0)
    max_depth: float = param("[m] farthest triangulated marker", 0.0, 100.0)
    distance_tolerance: float = param("[m] triangle side agreement", 0.0, 0.1)
    min_side: float = param("[m] shortest usable triangle side", 0.0, 0.1)
    max_hypotheses: int = param("[-] pose hypotheses scored", 1, 100000)
    score_chunk: int = param("[-] hypotheses per likelihood call", 1, 10**7)
    roll_steps: int = param("[-] roll samples of the shaft hypotheses", 1, 3600)
    shift_step: float = param("[m] axial step of the shaft hypotheses", 1e-5, 0.1)
    shift_count: int = param("[-] axial steps each side of the markers", 0, 1000)
    coarse_candidates: int = param("[-] distinct hypotheses given a short refinement", 1, 10000)
    coarse_iterations: int = param("[-] Gauss-Newton steps of that short refinement", 0, 100)
    final_candidates: int = param("[-] best of those given the full refinement", 1, 10000)
    distinct_translation: float = param("[m] hypotheses closer than this ...", 0.0, 1.0)
    distinct_rotation: float = param("[rad] ... and this are not distinct", 0.0, 3.2)

    def __post_init__(self) -> None:
        if self.min_depth >= self.max_depth:
            raise ConfigError(
                f"{TRACKER_NODE}.initialisation.min_depth", self.min_depth, "must be < max_depth"
            )


@dataclass(frozen=True)
class RecoveryConfig:
    """When the tracker is lost and when it tries a marker re-initialisation."""

    min_features: int = param("[-] fewer detected markers = lost", 0, 1000)
    min_confidence: float = param("[-] matched share below this = lost", 0.0, 1.0)
    reinit_confidence: float = param("[-] confidence below this is weak", 0.0, 1.0)
    reinit_after: float = param("[s] re-initialise after this long weak", 0.0, 1e3)
    reinit_margin: float = param("[-] log-likelihood gain a re-initialisation needs", 0.0, 1e3)
    reinit_units_per_frame: int = param(
        "[-] a weak estimate's re-initialisation runs this many units of work per frame", 1, 10**6
    )
    twin_turns: tuple[float, ...] = param(
        "[rad] turns about the shaft tried first on an implausible estimate", -3.1416, 3.1416
    )


@dataclass(frozen=True)
class TrackerConfig:
    """Every threshold, noise level, gate and count of the tracker, by group."""

    detection: DetectionConfig = field(metadata=group(DetectionConfig, "feature detection"))
    likelihood: LikelihoodConfig = field(metadata=group(LikelihoodConfig, "likelihood of a state"))
    particle_filter: ParticleFilterConfig = field(
        metadata=group(ParticleFilterConfig, "the particles")
    )
    output_filter: OutputFilterConfig = field(
        metadata=group(OutputFilterConfig, "the output filter")
    )
    drift: DriftConfig = field(metadata=group(DriftConfig, "the drift model"))
    fit: FitConfig = field(metadata=group(FitConfig, "the Gauss-Newton fit of the features"))
    initialisation: InitialisationConfig = field(
        metadata=group(InitialisationConfig, "the initialisation")
    )
    recovery: RecoveryConfig = field(metadata=group(RecoveryConfig, "lost and re-initialisation"))
    lumped_bound: LumpedBoundConfig = field(
        metadata=group(LumpedBoundConfig, "the lumped transforms the arm can produce")
    )

    @classmethod
    def from_yaml(cls, path: str | os.PathLike[str] = "tracker") -> TrackerConfig:
        """Load from ``config/tracker.yaml`` (or another file with an ``rcm_tracker`` section).

        Raises:
            ConfigError: a missing, unknown or invalid value.
        """
        return from_mapping(cls, load_yaml(path, node=TRACKER_NODE), TRACKER_NODE)

    def replace(self, **changes: object) -> TrackerConfig:
        """A copy with ``group__field=value`` changes (e.g. ``particle_filter__num_particles=150``).

        The changed groups are validated as when loaded (types, ranges).

        Raises:
            ConfigError: an unknown group or field, or an invalid value.
        """
        by_group: dict[str, dict[str, object]] = {}
        for key, value in changes.items():
            name, sep, sub = key.partition("__")
            if not sep or name not in {f.name for f in dataclasses.fields(self)}:
                raise ConfigError(f"{TRACKER_NODE}.{key}", value, "must be <group>__<field>")
            by_group.setdefault(name, {})[sub] = value
        groups = {}
        for name, fields in by_group.items():
            old = getattr(self, name)
            known = {f.name for f in dataclasses.fields(old)}
            for sub, value in fields.items():
                if sub not in known:
                    raise ConfigError(f"{TRACKER_NODE}.{name}.{sub}", value, "unknown field")
            values = {**dataclasses.asdict(old), **fields}
            groups[name] = from_mapping(type(old), values, f"{TRACKER_NODE}.{name}")
        return dataclasses.replace(self, **groups)
