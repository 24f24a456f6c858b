r"""The particles' motion model: random walk, motion-driven noise, Richter's joint noise.

reference/tracking.md 1.3. Over a frame gap ``dt`` with out-of-view joint motion ``dq``:

- ``E <- E A exp(xi) A^{-1}`` with ``A = FK_{n_b}(q_read)``, a body perturbation of the
  imaginary link n_b, ``xi ~ N(0, diag(sigma_t^2 I, sigma_r^2 I))``,
  ``sigma_t = rate_t sqrt(dt) + gain_t . |dq|``, ``sigma_r = rate_r sqrt(dt)``;
- a motion-driven rotation about the base origin (the RCM), ``E <- exp([0; w]) E``,
  ``w ~ N(0, (gain_r . |dq|)^2 I)``: with erroneous readings E drifts by rotations about the
  RCM as yaw and pitch move;
- Richter's out-of-view joint noise ``n_j ~ N(0, (factor |dq_j|)^2)``, folded into ``xi``
  through the body Jacobian of link n_b (the factor of
  :func:`rcm_control.lumped_error.propagate_joint_errors` for ``e_j`` alone);
- the corrections random-walk with ``sigma_joint_rate`` / ``sigma_jaw_rate``.

With the drift model the particles first move by its predicted increment of E, and the
motion-driven terms are scaled by how well it knows the joint errors (``scale``).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from rcm_control.exceptions import ConfigError
from rcm_control.kinematics import PsmKinematics
from rcm_control.linalg import exp6_batch
from rcm_control.tracking.config import TRACKER_NODE, ParticleFilterConfig
from rcm_control.tracking.projection import perturb

FloatArray = npt.NDArray[np.float64]


def state_walk_stds(sig_t: float, sig_r: float, sig_rcm: float, sig_c: FloatArray) -> FloatArray:
    """:meth:`MotionModel.walk_stds` as stds (9,) of (link-n_b twist, corrections).

    The rotation about the base is taken as a rotation of link n_b (its lever arm is left out).
    """
    return np.concatenate(([sig_t] * 3, [math.hypot(sig_r, sig_rcm)] * 3, sig_c))


class MotionModel:
    """Random-walk motion of the particles (see the module doc).

    Raises:
        ConfigError: a motion gain without one value per out-of-view joint.
    """

    def __init__(self, kin: PsmKinematics, cfg: ParticleFilterConfig) -> None:
        self.kin, self.cfg = kin, cfg
        self.gain_t = self._per_joint(cfg.motion_translation_gain, "motion_translation_gain")
        self.gain_r = self._per_joint(cfg.motion_rotation_gain, "motion_rotation_gain")

    def _per_joint(self, values: tuple[float, ...], name: str) -> FloatArray:
        if len(values) != self.kin.n_out:
            raise ConfigError(
                f"{TRACKER_NODE}.particle_filter.{name}", values, f"needs {self.kin.n_out} values"
            )
        return np.array(values, dtype=np.float64)

    def walk_stds(
        self, dt: float, dq: FloatArray, scale: float = 1.0
    ) -> tuple[float, float, float, FloatArray]:
        """The stds over ``dt`` [s] with out-of-view joint motion ``dq`` (n_out,).

        Returns:
            ``(translation [m], rotation [rad], rotation about the base from the joint motion
            [rad], corrections (n_in + 1,) [rad])``; ``scale`` multiplies the joint-motion terms
            (the drift model's posterior/prior ratio).
        """
        cfg = self.cfg
        sig_t = cfg.sigma_translation_rate * math.sqrt(dt) + scale * float(
            np.abs(dq) @ self.gain_t
        )
        sig_r = cfg.sigma_rotation_rate * math.sqrt(dt)
        sig_rcm = scale * float(np.abs(dq) @ self.gain_r)
        n_in = self.kin.n_in
        sig_c = math.sqrt(dt) * np.array([cfg.sigma_joint_rate] * n_in + [cfg.sigma_jaw_rate])
        return sig_t, sig_r, sig_rcm, sig_c

    def move(
        self,
        E: FloatArray,
        c: FloatArray,
        q: FloatArray,
        dq: FloatArray,
        stds: tuple[float, float, float, FloatArray],
        rng: np.random.Generator,
    ) -> tuple[FloatArray, FloatArray]:
        """Particles ``(E (N, 4, 4), c (N, .))`` moved by one step of :meth:`walk_stds` ``stds``."""
        kin, N = self.kin, len(E)
        sig_t, sig_r, sig_rcm, sig_c = stds
        xi = rng.normal(size=(N, 6)) * np.array([sig_t] * 3 + [sig_r] * 3)
        if sig_rcm > 0.0:  # rotation noise about the base (RCM) origin
            w = np.zeros((N, 6))
            w[:, 3:] = rng.normal(size=(N, 3)) * sig_rcm
            E = exp6_batch(w) @ E
        A = kin.nb_pose(q)
        sig_j = self.cfg.joint_noise_factor * np.abs(dq)
        if np.any(sig_j > 0.0):
            # generators of the out-of-view joint errors as body twists of link n_b: the factor
            # of propagate_joint_errors for e_j alone is exp(e_j S_j), S_j joint j's spatial
            # screw, whose body form Ad(A^-1) S_j is column j of the body Jacobian of link n_b
            gens = kin.out_of_view_jacobian(q).T
            xi += (rng.normal(size=(N, kin.n_out)) * sig_j) @ gens
        E = perturb(E, A, xi)
        c = c + rng.normal(size=(N, len(sig_c))) * sig_c
        return E, c
