"""Goals of the fault campaign and the soak: near a fixed pose, in view of both cameras."""

from __future__ import annotations

import numpy as np

from rcm_control.camera import StereoCamera
from rcm_control.exceptions import ConfigError


def goal_in_view(
    rng: np.random.Generator,
    T_c_home: np.ndarray,
    lo_m: float,
    hi_m: float,
    camera: StereoCamera,
    margin_px: float,
    draws: int,
) -> np.ndarray:
    """A goal ``lo_m``-``hi_m`` [m] from ``T_c_home`` (4, 4), in view of both cameras.

    The direction is random; a goal whose position does not project into both images
    ``margin_px`` from the border is drawn again, up to ``draws`` times.

    Raises:
        ConfigError: no such goal in ``draws`` draws (home out of view, or a range too large).
    """
    for _ in range(draws):
        d = rng.normal(size=3)
        T = np.array(T_c_home)
        T[:3, 3] += d / np.linalg.norm(d) * rng.uniform(lo_m, hi_m)
        uv_l, uv_r = camera.project(T[:3, 3][None])
        if camera.in_image(uv_l, margin_px).all() and camera.in_image(uv_r, margin_px).all():
            return T
    raise ConfigError(
        "campaign.goal_image_margin_px", margin_px, f"no goal in view in {draws} draws"
    )
