r"""Batched geometry of the visible tool: in-view chain, painted markers and the shaft.

Everything is expressed in frame n_b (link ``kin.n_out``, the last out-of-view link), because the
tracker and the renderer both place that frame in the camera (``T_c_nb``) and then need the
in-view part for many joint vectors at once (one per particle).

Marker normals (for visibility) follow from the tool file's geometry: every link body is taken
as a surface of revolution about its *body axis* and a marker's normal is the part of its position
orthogonal to that axis. The body axis of link L (n_b <= L < n) points to the next joint's origin
(z when that is at the origin: the shaft); for the last link and the jaws it is the tool's
approach direction (z of the tool-tip frame). This gives the shaft markers radial normals, the
wrist-pitch link markers normals about the pitch-to-yaw link, the yaw-pin markers +-z, and the
jaw markers the jaws' side faces.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from rcm_control.exceptions import ConfigError
from rcm_control.kinematics import PsmKinematics
from rcm_control.linalg import skew_batch

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]

#: Joint placements shorter than this [m] have no direction (the body axis is then z).
_AXIS_EPS = 1e-9
#: A disc whose normal has a z component beyond this takes its in-plane axes from x, not z.
_DISC_AXIS_SWITCH = 0.9
#: Visible shape of the LND beyond the tool file (all [m]): the metal clevis at the end of the
#: shaft (same radius) reaches this far beyond the shaft's stop, past the roll markers at z = 0;
CLEVIS_OVERHANG = 0.0015
#: the wrist link (from the pitch axis to the yaw pin's curved surface, so that the pin's end
#: faces with the pitch_3 markers stay free, as on the real tool's fork) and the yaw pin radius
#: (the pitch markers sit on it);
WRIST_RADIUS = 0.00275
#: the jaws' radius (the jaw markers sit on their side faces at +-0.75 mm).
JAW_RADIUS = 0.00075
#: From this many states on, disc_hidden first rules out (marker, part) pairs for all of them.
_PRUNE_MIN_STATES = 8
#: Slack [m] of the exact pair test of :func:`occluder_pairs` (round-off), and the smallest
#: squared segment length [m^2] that has a direction there.
_PAIR_TOLERANCE = 1e-9
_TINY_SQUARE = 1e-18
#: A marker counts as hidden by the shaft when the ray enters the cylinder at least this far [m]
#: before reaching it (markers on the shaft itself lie on its surface).
OCCLUSION_MARGIN = 5e-4


def _turned_z(T: FloatArray, angles: FloatArray) -> FloatArray:
    """``T @ Rz(angles)`` for poses T (N, 4, 4) or (4, 4): a mix of the first two columns."""
    c, s = np.cos(angles)[:, None], np.sin(angles)[:, None]
    out = np.empty((angles.shape[0], 4, 4))
    x, y = T[..., :, 0], T[..., :, 1]
    out[:, :, 0] = c * x + s * y
    out[:, :, 1] = c * y - s * x
    out[:, :, 2:] = T[..., :, 2:]
    return out


def _slid_z(T: FloatArray, d: FloatArray) -> FloatArray:
    """``T @ Tz(d)`` for poses T (N, 4, 4) or (4, 4): the origin moved along the z column."""
    out = np.empty((d.shape[0], 4, 4))
    out[:] = T
    out[:, :, 3] += d[:, None] * out[:, :, 2]
    return out


class ToolModel:
    """Markers, normals and shaft of a tool, and a batched in-view forward kinematics.

    Attributes:
        marker_names: names in the tool file's order.
        marker_links: (M,) 1-based link of each marker.
        marker_positions: (M, 3) [m] in their link frames.
        marker_normals: (M, 3) unit outward normals in their link frames.
        shaft_radius, shaft_start, shaft_stop: the shaft cylinder along z of link n_b [m].
        wrist_radius, jaw_radius: radii of the wrist parts and the jaws [m] (the module's
            ``WRIST_RADIUS`` and ``JAW_RADIUS`` unless given: the renderer's tool may differ).
    """

    def __init__(
        self,
        kin: PsmKinematics,
        wrist_radius: float = WRIST_RADIUS,
        jaw_radius: float = JAW_RADIUS,
    ) -> None:
        self.kin = kin
        self.wrist_radius, self.jaw_radius = float(wrist_radius), float(jaw_radius)
        if not kin.markers:
            raise ConfigError(f"{kin.name}.markers", [], "the tool file defines no markers")
        if kin.shaft is None or kin.shaft.link != kin.n_out:
            raise ConfigError(
                f"{kin.name}.shaft.link",
                None if kin.shaft is None else kin.shaft.link,
                f"the shaft must be on link n_b = {kin.n_out}",
            )
        self.marker_names = tuple(m.name for m in kin.markers)
        self.marker_links = np.array([m.link for m in kin.markers], dtype=np.intp)
        bad = self.marker_links[self.marker_links < kin.n_out]
        if bad.size:
            raise ConfigError(
                f"{kin.name}.markers.link", int(bad[0]), f"markers must be on links >= {kin.n_out}"
            )
        self.marker_positions = np.array([m.position for m in kin.markers], dtype=np.float64)
        self.marker_normals = np.array(
            [self._normal(m.link, np.array(m.position)) for m in kin.markers]
        )
        self.shaft_radius = kin.shaft.radius
        self.shaft_start, self.shaft_stop = kin.shaft.start, kin.shaft.stop
        self.clevis_stop = kin.shaft.stop + CLEVIS_OVERHANG
        self._placements = [kin.joints[j].placement() for j in range(kin.n_out, kin.n)]
        self._prismatic = [bool(kin.is_prismatic[j]) for j in range(kin.n_out, kin.n)]
        #: links (1-based) that carry markers, and the marker indices on each
        self.groups: list[tuple[int, IntArray]] = [
            (int(link), np.flatnonzero(self.marker_links == link))
            for link in np.unique(self.marker_links)
        ]
        # markers_in as one product: the (3, 4) poses of the G marker links side by side times
        # this (4 G, 2 M) block matrix give positions [p; 1] and normals [n; 0] of every marker
        M = self.n_markers
        block = np.zeros((4 * len(self.groups), 2 * M))
        for g, (_, idx) in enumerate(self.groups):
            block[4 * g : 4 * g + 3, idx] = self.marker_positions[idx].T
            block[4 * g + 3, idx] = 1.0
            block[4 * g : 4 * g + 3, M + idx] = self.marker_normals[idx].T
        self._marker_block_T = np.ascontiguousarray(block.T)  # (2 M, 4 G)

    def _body_axis(self, link: int) -> FloatArray:
        kin = self.kin
        if link >= kin.n:
            z_tip = kin.tooltip_offset[:3, 2]
            return z_tip / np.linalg.norm(z_tip)
        p = kin.joints[link].placement()[:3, 3]  # joint link+1 (0-based index link)
        norm = np.linalg.norm(p)
        return p / norm if norm > _AXIS_EPS else np.array([0.0, 0.0, 1.0])

    def _normal(self, link: int, p: FloatArray) -> FloatArray:
        axis = self._body_axis(link)
        radial = p - (p @ axis) * axis
        if np.linalg.norm(radial) > _AXIS_EPS:
            return radial / np.linalg.norm(radial)
        return axis * (np.sign(p @ axis) or 1.0)

    @property
    def n_markers(self) -> int:
        """Number of markers M."""
        return len(self.marker_names)

    def in_view_frames(self, q_in: FloatArray, jaw: FloatArray) -> dict[int, FloatArray]:
        """Poses ``T_nb_link`` (N, 4, 4) of links n_b..n and the two jaws (n+1, n+2).

        Args:
            q_in: (N, n - n_b) in-view joint values (already corrected).
            jaw: (N,) jaw angles [rad]; the jaws are link n rotated by +-jaw/2 about z.
        """
        N = q_in.shape[0]
        n_out, n = self.kin.n_out, self.kin.n
        T = np.broadcast_to(np.eye(4), (N, 4, 4))
        frames = {n_out: T}
        for k, (M, prismatic) in enumerate(zip(self._placements, self._prismatic, strict=True)):
            placed = M if k == 0 else T @ M  # link n_b is the identity
            T = _slid_z(placed, q_in[:, k]) if prismatic else _turned_z(placed, q_in[:, k])
            frames[n_out + 1 + k] = T
        frames[n + 1] = _turned_z(T, 0.5 * jaw)
        frames[n + 2] = _turned_z(T, -0.5 * jaw)
        return frames

    def cylinders(
        self, T_x_nb: FloatArray, frames: dict[int, FloatArray]
    ) -> list[tuple[FloatArray, FloatArray, float]]:
        """The tool's parts as cylinders ``(p0 (N, 3), p1 (N, 3), radius)`` in frame x.

        Shaft with clevis, wrist link, yaw pin and the two jaws (see the module constants).
        """
        n, nb = self.kin.n, self.kin.n_out
        jaw_len = self.kin.jaw.length if self.kin.jaw is not None else 0.0
        pin_r = WRIST_RADIUS  # the yaw pin's radius (the pitch markers sit on it)

        def pt(link: int, p: tuple[float, float, float]) -> FloatArray:
            T = T_x_nb @ frames[link]
            return T[:, :3, :3] @ np.array(p) + T[:, :3, 3]

        parts = [
            (
                pt(nb, (0, 0, self.shaft_start)),
                pt(nb, (0, 0, self.clevis_stop)),
                self.shaft_radius,
            ),
            (pt(n, (0, 0, -pin_r)), pt(n, (0, 0, pin_r)), pin_r),
        ]
        if n - nb >= 2:
            # the wrist link (a fork in the real tool) ends at the yaw pin's curved surface,
            # leaving the pin's end faces (the pitch_3 markers) free
            a, b = pt(nb + 1, (0, 0, 0)), pt(n, (0, 0, 0))
            ab = b - a
            length = np.linalg.norm(ab, axis=1, keepdims=True)
            b = a + ab * np.maximum(length - pin_r, 0.0) / np.maximum(length, _AXIS_EPS)
            parts.append((a, b, self.wrist_radius))
        for j in (n + 1, n + 2):
            parts.append((pt(j, (0, 0, 0)), pt(j, (0, jaw_len, 0)), self.jaw_radius))
        return parts

    def hidden(
        self,
        P_c: FloatArray,
        T_c_nb: FloatArray,
        frames: dict[int, FloatArray],
        eyes: FloatArray,
        parts: list[tuple[FloatArray, FloatArray, float]] | None = None,
        candidates: npt.NDArray[np.bool_] | None = None,
    ) -> npt.NDArray[np.bool_]:
        """Which marker points (N, M, 3) (camera frame) the tool's parts hide from each eye.

        Args:
            P_c: (N, M, 3) marker points in the left camera frame.
            T_c_nb: (N, 4, 4) link-n_b poses.
            frames: :meth:`in_view_frames` of the N joint vectors.
            eyes: (E, 3) optical centres in the left camera frame.
            parts: :meth:`cylinders` of these states in the left camera, if already computed.
            candidates: (M,) markers to test (e.g. those facing an eye in some state); the
                others are reported not hidden. None: all.

        Returns:
            (E, N, M) boolean.
        """
        if parts is None:
            parts = self.cylinders(T_c_nb, frames)
        p0 = np.stack([p[0] for p in parts], axis=1)  # (N, C, 3)
        p1 = np.stack([p[1] for p in parts], axis=1)
        radii = np.array([p[2] for p in parts])
        e = eyes[:, None, None, :]
        if candidates is None:
            return hidden_by_cylinders(P_c[None] - e, p0[None] - e, p1[None] - e, radii)
        out = np.zeros((len(eyes), *P_c.shape[:2]), dtype=bool)
        cols = np.flatnonzero(candidates)
        if cols.size:
            out[:, :, cols] = hidden_by_cylinders(
                P_c[None, :, cols] - e, p0[None] - e, p1[None] - e, radii
            )
        return out

    def disc_hidden(
        self,
        P_c: FloatArray,
        normals: FloatArray,
        radius: float,
        T_c_nb: FloatArray,
        frames: dict[int, FloatArray],
        eyes: FloatArray,
        parts: list[tuple[FloatArray, FloatArray, float]] | None = None,
        candidates: npt.NDArray[np.bool_] | None = None,
    ) -> npt.NDArray[np.bool_]:
        """:meth:`hidden` for the marker discs: the centre or any of 4 rim points hidden.

        A partly covered disc is a sliver whose centroid lies off its centre (1.3-1.5 px on
        the bench), so it is counted hidden. The rim points lie ``radius`` [m] from the
        centre along two orthogonal directions in the disc's plane (``normals`` (N, M, 3)).
        With many states, only the (marker, part) pairs that :func:`occluder_pairs` cannot
        rule out for every state are tested.

        Returns:
            (E, N, M) boolean.
        """
        if parts is None:
            parts = self.cylinders(T_c_nb, frames)
        N, M = P_c.shape[:2]
        out = np.zeros((len(eyes), N, M), dtype=bool)
        cols = np.arange(M) if candidates is None else np.flatnonzero(candidates)
        if cols.size == 0:
            return out
        p0 = np.stack([p[0] for p in parts], axis=1)  # (N, C, 3)
        p1 = np.stack([p[1] for p in parts], axis=1)
        radii = np.array([p[2] for p in parts])
        P, nrm = P_c[:, cols], normals[:, cols]
        if N >= _PRUNE_MIN_STATES:
            m_idx, k_idx = occluder_pairs(P, p0, p1, radii, eyes, radius)
        else:  # a few states: every pair is cheaper than the bound
            m_idx, k_idx = (a.ravel() for a in np.indices((cols.size, len(radii))))
        if m_idx.size == 0:
            return out
        P, nrm = P[:, m_idx], nrm[:, m_idx]  # (N, K, 3): one row per pair
        ref = np.zeros_like(nrm)
        along_z = np.abs(nrm[..., 2]) > _DISC_AXIS_SWITCH
        ref[..., 2] = ~along_z  # any direction not along the normal
        ref[..., 0] = along_z
        u = _cross(nrm, ref)
        u /= np.sqrt(_dot(u, u))[..., None]
        v = _cross(nrm, u)
        pts = np.stack((P, P + radius * u, P - radius * u, P + radius * v, P - radius * v), axis=2)
        e = eyes[:, None, None, None, :]
        hid = _ray_hidden(
            pts[None] - e,
            p0[None, :, k_idx, None] - e,
            p1[None, :, k_idx, None] - e,
            radii[k_idx, None],
        ).any(axis=-1)  # (E, N, K)
        # OR of each marker's pairs: a one-hot (K, M') product
        onehot = np.zeros((m_idx.size, cols.size), dtype=np.float32)
        onehot[np.arange(m_idx.size), m_idx] = 1.0
        out[:, :, cols] = (hid.astype(np.float32) @ onehot) > 0.0
        return out

    def state_jacobian(
        self,
        frames: dict[int, FloatArray],
        links: IntArray,
        p: FloatArray,
        direction: bool = False,
    ) -> FloatArray:
        r"""Derivatives (K, 3, 6 + n_in + 1) of points (or directions) in frame n_b by the state.

        The state is a body twist ``[v; w]`` of link n_b (``T_c_nb exp(xi)``), then the in-view
        joint corrections and the jaw correction; columns ``v: I``, ``w: -[p]x``, joint k:
        ``z_k x (p - o_k)`` (revolute) or ``z_k`` (prismatic) for links it moves, jaw:
        ``+-z_n x (p - o_n) / 2`` for the two jaws (links n+1, n+2).

        Args:
            frames: :meth:`in_view_frames` of one state (N = 1).
            links: (K,) 1-based link of each point.
            p: (K, 3) points (or unit directions, ``direction``) in frame n_b.
            direction: directions: no translation columns, no joint origins.
        """
        kin = self.kin
        n_out, n, n_in = kin.n_out, kin.n, kin.n_in
        K = p.shape[0]
        J = np.zeros((K, 3, 6 + n_in + 1))
        if not direction:
            J[:, :, :3] = np.eye(3)
        J[:, :, 3:6] = -skew_batch(p)  # w x p = -[p]x w

        def turn(axis: FloatArray, origin: FloatArray) -> FloatArray:
            return (p if direction else p - origin) @ skew_batch(axis).T  # axis x (p - o)

        for k, (M, prismatic) in enumerate(zip(self._placements, self._prismatic, strict=True)):
            F = frames[n_out + k][0] @ M  # joint n_out + 1 + k turns about z of this frame
            moved = links >= n_out + 1 + k
            if prismatic:
                if not direction:
                    J[moved, :, 6 + k] = F[:3, 2]
            else:
                J[moved, :, 6 + k] = turn(F[:3, 2], F[:3, 3])[moved]
        Fn = frames[n][0]
        jaw_turn = turn(Fn[:3, 2], Fn[:3, 3])
        for link, sign in ((n + 1, 0.5), (n + 2, -0.5)):
            on = links == link
            J[on, :, 6 + n_in] = sign * jaw_turn[on]
        return J

    def markers_in_nb(self, q_in: FloatArray, jaw: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Marker positions and unit normals (N, M, 3) each, in frame n_b."""
        return self.markers_in(np.eye(4)[None], self.in_view_frames(q_in, jaw))

    def markers_in(
        self, T_x_nb: FloatArray, frames: dict[int, FloatArray]
    ) -> tuple[FloatArray, FloatArray]:
        """Marker positions and unit normals (N, M, 3) in a frame x.

        Args:
            T_x_nb: (N or 1, 4, 4) pose of frame n_b in x.
            frames: :meth:`in_view_frames` of the N joint vectors.
        """
        # (N, 4 G, 3): the link poses transposed, [R^T; t^T] stacked
        Tt = np.concatenate(
            [np.swapaxes(T_x_nb @ frames[link], 1, 2)[..., :3] for link, _ in self.groups], axis=1
        )
        out = self._marker_block_T @ Tt  # (N, 2 M, 3): [p; 1] -> R p + t, [n; 0] -> R n
        M = self.n_markers
        return out[:, :M], out[:, M:]


def _dot(a: FloatArray, b: FloatArray) -> FloatArray:
    """Dot product over the last axis (3), broadcast (faster than a sum over a tiny axis)."""
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """Cross product over the last axis (3), broadcast (faster than np.cross on small arrays)."""
    return np.stack(
        (
            a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
            a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
            a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0],
        ),
        axis=-1,
    )


def segment_distance(a0: FloatArray, a1: FloatArray, b0: FloatArray, b1: FloatArray) -> FloatArray:
    """Distances (...) between the segments ``a0 a1`` and ``b0 b1`` (..., 3), broadcast.

    The closest points of the two lines, clamped to the segments (Ericson, Real-Time Collision
    Detection, 5.1.9); the first segment must not be degenerate.
    """
    d1, d2, r = a1 - a0, b1 - b0, a0 - b0
    a, e, f = _dot(d1, d1), _dot(d2, d2), _dot(d2, r)
    c, b = _dot(d1, r), _dot(d1, d2)
    denom = a * e - b * b
    general = denom > _TINY_SQUARE
    s = np.where(general, np.clip((b * f - c * e) / np.where(general, denom, 1.0), 0.0, 1.0), 0.0)
    e_ok = e > _TINY_SQUARE
    t = np.where(e_ok, (b * s + f) / np.where(e_ok, e, 1.0), 0.0)
    s = np.where(
        ~e_ok | (t < 0.0),
        np.clip(-c / a, 0.0, 1.0),
        np.where(t > 1.0, np.clip((b - c) / a, 0.0, 1.0), s),
    )
    t = np.clip(t, 0.0, 1.0)
    gap = a0 + s[..., None] * d1 - b0 - t[..., None] * d2
    return np.sqrt(_dot(gap, gap))


def occluder_pairs(
    P: FloatArray,
    p0: FloatArray,
    p1: FloatArray,
    radii: FloatArray,
    eyes: FloatArray,
    pad: float,
) -> tuple[IntArray, IntArray]:
    """(marker, part) pairs ``(m (K,), k (K,))`` where part k may hide a point near marker m.

    A part hides a point only if the segment from the eye to the point comes within the
    part's radius of its axis segment. The segment distance moves by at most the sum of the
    endpoints' moves, so a pair is ruled out for all N states when, at the states' mean, it
    exceeds ``radius + pad + spread_m + spread_k`` in every eye (the spreads: the farthest
    state from the mean; ``pad`` [m]: points within it of the marker, the disc's rim).

    Args:
        P: (N, M, 3) marker centres [m].
        p0: (N, C, 3) start of each part's axis [m].
        p1: (N, C, 3) its end [m].
        radii: (C,) the parts' radii [m].
        eyes: (E, 3) optical centres [m].
        pad: [m] extra reach around each marker centre.
    """
    P_ref, p0_ref, p1_ref = P.mean(axis=0), p0.mean(axis=0), p1.mean(axis=0)

    def spread(x: FloatArray, ref: FloatArray) -> FloatArray:
        dx = x - ref
        return np.sqrt(_dot(dx, dx).max(axis=0))

    s_m = spread(P, P_ref)  # (M,)
    s_k = np.maximum(spread(p0, p0_ref), spread(p1, p1_ref))  # (C,)
    D = segment_distance(
        eyes[:, None, None, :], P_ref[None, :, None, :], p0_ref[None, None], p1_ref[None, None]
    )  # (E, M, C)
    bound = radii[None, :] + pad + s_m[:, None] + s_k[None, :] + _PAIR_TOLERANCE
    m_idx, k_idx = np.nonzero((D <= bound[None]).any(axis=0))
    return m_idx, k_idx


def _ray_hidden(
    P: FloatArray, p0: FloatArray, p1: FloatArray, radii: FloatArray
) -> npt.NDArray[np.bool_]:
    """Whether cylinders (axes ``p0 p1``, ``radii``) hide points ``P`` from the eye at the origin.

    All broadcast against each other: P, p0, p1 (..., 3), radii (...). See
    :func:`hidden_by_cylinders`.
    """
    axis = p1 - p0
    length = np.sqrt(_dot(axis, axis))
    d = axis / np.where(length > 0.0, length, 1.0)[..., None]
    P_ax = _dot(P, d)
    p0_ax = _dot(p0, d)
    # with a = P - (P.d) d and b = p0 - (p0.d) d: a.a, a.b, b.b from plain dot products
    qa = _dot(P, P) - P_ax * P_ax
    qb = _dot(P, p0) - P_ax * p0_ax
    qc = _dot(p0, p0) - p0_ax * p0_ax - radii * radii
    disc = qb * qb - qa * qc
    ok = (disc > 0.0) & (qa > 0.0)
    s1 = (qb - np.sqrt(np.where(ok, disc, 0.0))) / np.where(qa > 0.0, qa, 1.0)
    dist = np.sqrt(_dot(P, P))
    axial = s1 * P_ax - p0_ax
    return (
        ok
        & (s1 > 0.0)
        & (s1 * dist < dist - OCCLUSION_MARGIN)
        & (axial >= 0.0)
        & (axial <= length)
    )


def hidden_by_cylinders(
    P: FloatArray, p0: FloatArray, p1: FloatArray, radii: FloatArray
) -> npt.NDArray[np.bool_]:
    r"""Which points (..., M, 3) any of C cylinders hides from the eye at the origin.

    Cylinder k has radius ``radii[k]`` and its axis from ``p0[..., k]`` to ``p1[..., k]``
    (..., C, 3). With ``a = P_perp`` and ``b = p0_perp`` (components orthogonal to the axis),
    the ray ``s P`` enters the cylinder at the smaller root of ``|s a - b|^2 = R^2``; the point
    is hidden when that root lies within the cylinder's length and :data:`OCCLUSION_MARGIN`
    before the point. End caps are ignored.

    Returns:
        (..., M) boolean.
    """
    hidden = _ray_hidden(
        P[..., None, :, :], p0[..., :, None, :], p1[..., :, None, :], radii[:, None]
    )
    return hidden.any(axis=-2)
