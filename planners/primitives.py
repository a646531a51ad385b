"""Candidate motion primitives: the perturbed family of overtaking paths (section III-A, Fig. 1, Fig. 4).

Every candidate is a planar path ``X(u) = (x(u), y(u))``, ``u in [0, 1]``, made of ``S = 3``
quintic Bezier segments (eq. (1), degree 5, control points in :mod:`planners.bezier`):

1. lane change from the ego state out to the passing lane,
2. pass along the passing lane for ``pass_length`` metres,
3. lane change back to the return lane.

Segment ``i`` covers ``u in [i/3, (i+1)/3]`` with local parameter ``tau = 3u - i``, so a
derivative of order ``o`` w.r.t. the global ``u`` is ``3**o`` times the ``tau``-derivative.

Joint states. Each segment is the quintic Hermite interpolant of the position, first and
second derivative at its two end states, so sharing those three values at a joint makes the
concatenated curve C2 in ``u`` (position, heading and curvature continuous, and the time
scaling's ``X'(u)``, ``X''(u)`` continuous). At ``u = 0`` the curve has the ego position,
``X'`` along the ego heading with ``|dX/dtau|`` = chord of segment 1, and the ego curvature;
every later joint is parallel to the road (heading 0) with zero curvature (``X''`` along the
road). Because all segments span the same ``u`` but not the same length, the parameter speed
and tangential ``X''`` at the two inner joints come from a small table in the ratio ``r`` of
the pass-leg chord to the lane-change chord (``_JOINT_*``, tuned offline for the smallest
peak curvature of the lane changes while the straight pass leg keeps moving forward): equal
chords give the uniform, minimum-jerk case; a short pass leg gets a slower joint. The end
(``u = 1``) has ``|dX/dtau|`` = chord of segment 3.

Perturbation (Fig. 4): ``N = P x Q`` overtaking candidates from uniform sampling of the
intermediate states: ``P`` lateral positions of the passing-lane leg (``y_pass`` plus offsets
uniform on ``[-lateral_span/2, lateral_span/2]``) times ``Q`` lane-change lengths (x-extent of
segments 1 and 3, uniform on ``lane_change_length_range``); the pass leg (segment 2) always has
x-extent ``pass_length``.

Ordering: overtaking candidate ``j = p * Q + q`` has lateral index ``p`` and longitudinal index
``q`` (``q`` runs fastest). The paper's classes (section III-B) are ``m`` adjacent candidates,
``class c = {c*m, ..., c*m + m - 1}`` (:func:`class_of`, :func:`class_members`); these helpers
use overtaking indices ``j``. In :func:`candidate_family` the lane-keeping candidate comes
first, so overtaking candidate ``j`` has family index ``j + 1``.

Lane keeping (and SLOW-DOWN, which is the same path driven with a velocity scale ``s < 1``) is
one candidate of the same 3-segment shape: from the ego state to the lane centre ``y_lane`` in
the first third of its length (or, ``prompt_return`` in :func:`candidate_family`, within
``LANE_KEEP_RETURN_TIME`` at the ego speed), then straight along it.

Frame (see :mod:`overtake_env.features`): x along the road, y across it, heading from +x
towards +y, curvature positive when turning towards +y. ``EgoState.heading`` is taken as the
direction of travel; for highway-env's kinematic bicycle that is yaw + slip angle, see
:func:`bicycle_course_curvature`. SI units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property, lru_cache

import numpy as np

from planners.bezier import bezier_derivative_matrix
from planners.trajectory import EgoState

__all__ = [
    "OVERTAKE",
    "LANE_KEEP",
    "N_SEGMENTS",
    "DEGREE",
    "PrimitiveConfig",
    "CandidateSet",
    "NominalTiming",
    "overtaking_candidates",
    "lane_keeping_candidate",
    "prompt_lane_keeping",
    "prompt_return_reach",
    "candidate_family",
    "partial_lane_change_scale",
    "class_of",
    "class_members",
    "n_classes",
    "bicycle_course_curvature",
]

LANE_KEEP = 0
"""``CandidateSet.kind`` of the lane-keeping (and slow-down) candidate."""
LANE_KEEP_RETURN_TIME = 2.5
"""[s] with ``prompt_return`` the lane-keeping candidate of :func:`candidate_family` is back at
the lane centre after this time at the ego speed (at least half the shortest, at most the
longest lane-change length)."""
OVERTAKE = 1
"""``CandidateSet.kind`` of an overtaking candidate."""

N_SEGMENTS = 3
"""Bezier segments per candidate (lane change out, pass, return)."""
DEGREE = 5
"""Degree of every segment (quintic, section III-A)."""

_HIGHWAY_ENV_LENGTH = 5.0  # highway-env Vehicle.LENGTH [m]


# --------------------------------------------------------------------------------------------
# Configuration
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PrimitiveConfig:
    """Perturbation grid of section III-A: ``P`` lateral x ``Q`` longitudinal samples (Fig. 4).

    Fields (allowed ranges are checked on construction):

    - ``P``: lateral samples of the passing-lane leg, integer in [1, 100].
    - ``Q``: longitudinal samples (lane-change lengths), integer in [1, 100].
    - ``lateral_span`` [m]: width of the uniform lateral offsets around the passing-lane
      centre, in [0, 4] (one lane width); must be > 0 when ``P > 1`` (else duplicates).
    - ``lane_change_length_range`` [m]: (min, max) x-extent of the out and back lane changes,
      1 <= min <= max <= 1000, min < max when ``Q > 1``. The default minimum of 40 m keeps
      the peak lateral acceleration of a 4.5 m shift under 4 m/s^2 at 15 m/s (about
      5.4-5.8 * shift / length^2 * v^2, depending on the pass-leg ratio).
    - ``lane_keep_length`` [m]: length of the lane-keeping candidate in
      :func:`candidate_family`, in (0, 5000]; ``None`` = the longest overtaking candidate's
      x-extent (``2 * max lane-change length + pass_length``) so both cover the same horizon.

    The defaults (P, Q) = (8, 10) give 80 overtaking + 1 lane-keeping = 81 candidates, the
    paper's largest Table I row; (4, 5), (5, 8), (6, 10) give 21, 41, 61.
    """

    P: int = 8
    Q: int = 10
    lateral_span: float = 1.0
    lane_change_length_range: tuple[float, float] = (40.0, 70.0)
    lane_keep_length: float | None = None

    def __post_init__(self) -> None:
        for name in ("P", "Q"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                raise ValueError(f"PrimitiveConfig.{name} must be an integer in [1, 100], got {value!r}")
            if not 1 <= value <= 100:
                raise ValueError(f"PrimitiveConfig.{name} must be in [1, 100], got {value}")
        span = self.lateral_span
        if (
            isinstance(span, bool)
            or not isinstance(span, (int, float, np.floating, np.integer))
            or not 0.0 <= span <= 4.0
        ):
            raise ValueError(f"PrimitiveConfig.lateral_span must be in [0, 4] m, got {span!r}")
        if self.P > 1 and span == 0.0:
            raise ValueError(
                "PrimitiveConfig.lateral_span must be in (0, 4] m when P > 1 (the P offsets would coincide)"
            )
        rng = self.lane_change_length_range
        try:
            lo, hi = (float(v) for v in rng)
        except (TypeError, ValueError):
            raise ValueError(
                "PrimitiveConfig.lane_change_length_range must be a pair (min, max) in [1, 1000] m, "
                f"got {rng!r}"
            ) from None
        if not (1.0 <= lo <= hi <= 1000.0):
            raise ValueError(
                "PrimitiveConfig.lane_change_length_range must satisfy 1 <= min <= max <= 1000 m, "
                f"got {rng!r}"
            )
        if self.Q > 1 and lo == hi:
            raise ValueError(
                "PrimitiveConfig.lane_change_length_range needs min < max when Q > 1 "
                "(the Q lengths would coincide)"
            )
        object.__setattr__(self, "lane_change_length_range", (lo, hi))
        keep = self.lane_keep_length
        if keep is not None and (
            isinstance(keep, bool)
            or not isinstance(keep, (int, float, np.floating, np.integer))
            or not 0.0 < keep <= 5000.0
        ):
            raise ValueError(f"PrimitiveConfig.lane_keep_length must be None or in (0, 5000] m, got {keep!r}")

    @property
    def n_overtaking(self) -> int:
        """Number of overtaking candidates N = P * Q."""
        return self.P * self.Q

    @property
    def n_family(self) -> int:
        """Size of :func:`candidate_family`: N overtaking + 1 lane keeping."""
        return self.P * self.Q + 1

    def lateral_offsets(self) -> np.ndarray:
        """The P uniform lateral offsets [m] of the passing leg from the passing-lane centre."""
        if self.P == 1:
            return np.zeros(1)
        return np.linspace(-0.5 * self.lateral_span, 0.5 * self.lateral_span, self.P)

    def lane_change_lengths(self) -> np.ndarray:
        """The Q uniform lane-change lengths [m] (x-extent of segments 1 and 3)."""
        lo, hi = self.lane_change_length_range
        if self.Q == 1:
            return np.array([0.5 * (lo + hi)])
        return np.linspace(lo, hi, self.Q)


# --------------------------------------------------------------------------------------------
# Class helpers (section III-B)
# --------------------------------------------------------------------------------------------


def _check_positive_int(value: object, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name} must be an integer, got {type(value).__name__}")
    if value < 1:
        raise ValueError(f"{name} must be >= 1, got {value}")
    return int(value)


def n_classes(m: int, n_candidates: int) -> int:
    """Number of classes c = ceil(N / m) of m adjacent candidates (section III-B)."""
    m = _check_positive_int(m, "m")
    n_candidates = _check_positive_int(n_candidates, "n_candidates")
    return -(-n_candidates // m)


def class_of(index: int | np.ndarray, m: int) -> int | np.ndarray:
    """Class ``index // m`` of overtaking candidate(s) ``index`` with m adjacent per class (III-B)."""
    m = _check_positive_int(m, "m")
    idx = np.asarray(index)
    if not np.issubdtype(idx.dtype, np.integer):
        raise TypeError(f"index must be integer(s), got dtype {idx.dtype}")
    if (idx < 0).any():
        raise ValueError("index must be >= 0")
    out = idx // m
    return int(out) if out.ndim == 0 else out


def class_members(c: int, m: int, n_candidates: int) -> np.ndarray:
    """Overtaking indices of class c: ``c*m .. min((c+1)*m, N) - 1`` (section III-B)."""
    total = n_classes(m, n_candidates)
    if isinstance(c, bool) or not isinstance(c, (int, np.integer)):
        raise TypeError(f"c must be an integer, got {type(c).__name__}")
    if not 0 <= c < total:
        raise ValueError(f"class c must be in [0, {total - 1}] for m={m}, N={n_candidates}, got {c}")
    return np.arange(c * m, min((c + 1) * m, n_candidates))


# --------------------------------------------------------------------------------------------
# Candidate set
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class NominalTiming:
    """Each candidate traversed at constant ``speed``: K samples per candidate (arrays (N, K[, 2]))."""

    t: np.ndarray  # (N, K) [s], from 0 to arc_length / speed
    u: np.ndarray  # (N, K) path parameter at t
    position: np.ndarray  # (N, K, 2) [m]
    velocity: np.ndarray  # (N, K, 2) [m/s], speed * unit tangent
    arc_length: np.ndarray  # (N,) [m], total path length
    speed: float  # [m/s]


# Power-basis coefficients c = M p of a quintic in Bernstein form, M[j, i] = C(5, j) C(j, i) (-1)^(j - i);
# well conditioned at degree 5 on [0, 1] (entries <= 20), used only for fast Horner evaluation.
_BERNSTEIN_TO_MONOMIAL = np.array(
    [[math.comb(DEGREE, j) * math.comb(j, i) * (-1) ** (j - i) if i <= j else 0 for i in range(DEGREE + 1)]
     for j in range(DEGREE + 1)],
    dtype=np.float64,
)


@lru_cache(maxsize=16)
def _dense_tables(n_dense: int) -> tuple[np.ndarray, np.ndarray]:
    # Transposed first and second tau-derivative matrices on a per-segment grid, and the global
    # u of the stitched grid (the shared joint node is kept once).
    tau = np.linspace(0.0, 1.0, n_dense)
    d12 = np.ascontiguousarray(
        np.concatenate([bezier_derivative_matrix(DEGREE, tau, 1), bezier_derivative_matrix(DEGREE, tau, 2)]).T
    )  # (6, 2m): first then second tau-derivative
    u = np.concatenate([[0.0], ((np.arange(N_SEGMENTS)[:, None] + tau[None, 1:]) / N_SEGMENTS).ravel()])
    d12.flags.writeable = False
    u.flags.writeable = False
    return d12, u


def _readonly(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


@dataclass(frozen=True, eq=False)
class CandidateSet:
    """A batch of N candidate paths, 3 quintic Bezier segments each (section III-A).

    ``control_points`` (N, 3, 6, 2) [m]; ``kind`` (N,) :data:`OVERTAKE` or :data:`LANE_KEEP`;
    ``lateral_index`` / ``longitudinal_index`` (N,) the perturbation indices p, q (-1 for lane
    keeping). Arrays are stored read-only.
    """

    control_points: np.ndarray
    kind: np.ndarray
    lateral_index: np.ndarray
    longitudinal_index: np.ndarray

    def __post_init__(self) -> None:
        cp = np.array(self.control_points, dtype=np.float64)
        if cp.ndim != 4 or cp.shape[1:] != (N_SEGMENTS, DEGREE + 1, 2):
            raise ValueError(f"control_points must have shape (N, 3, 6, 2), got {cp.shape}")
        if not np.isfinite(cp).all():
            raise ValueError("control_points must be finite")
        n = cp.shape[0]
        object.__setattr__(self, "control_points", _readonly(cp))
        for name in ("kind", "lateral_index", "longitudinal_index"):
            arr = np.array(getattr(self, name))
            if arr.shape != (n,) or (n and not np.issubdtype(arr.dtype, np.integer)):
                raise ValueError(
                    f"CandidateSet.{name} must be an integer array of shape ({n},), "
                    f"got {arr.shape} {arr.dtype}"
                )
            object.__setattr__(self, name, _readonly(arr.astype(np.int64)))
        if not ((self.kind == OVERTAKE) | (self.kind == LANE_KEEP)).all():
            raise ValueError("CandidateSet.kind values must be OVERTAKE or LANE_KEEP")

    def __len__(self) -> int:
        return self.control_points.shape[0]

    # -- batch manipulation --------------------------------------------------------------

    def subset(self, indices: np.ndarray | list[int]) -> CandidateSet:
        """Candidates at ``indices`` (integer array or boolean mask), in that order."""
        idx = np.asarray(indices)
        n = len(self)
        if idx.dtype == bool:
            if idx.shape != (n,):
                raise ValueError(f"boolean mask must have shape ({n},), got {idx.shape}")
            idx = np.flatnonzero(idx)
        elif idx.size == 0:
            idx = idx.astype(np.int64)
        elif not np.issubdtype(idx.dtype, np.integer):
            raise TypeError(f"indices must be integers or a boolean mask, got dtype {idx.dtype}")
        idx = idx.reshape(-1)
        if idx.size and (idx.min() < -n or idx.max() >= n):
            raise ValueError(f"indices out of range for {n} candidates")
        # Rows of a validated set are valid: built without __post_init__'s checks and copies.
        out = object.__new__(CandidateSet)
        for name in ("control_points", "kind", "lateral_index", "longitudinal_index"):
            object.__setattr__(out, name, _readonly(getattr(self, name)[idx]))
        return out

    def concatenate(self, other: CandidateSet) -> CandidateSet:
        """This set followed by ``other``."""
        if not isinstance(other, CandidateSet):
            raise TypeError(f"can only concatenate a CandidateSet, got {type(other).__name__}")
        return CandidateSet(
            np.concatenate([self.control_points, other.control_points]),
            np.concatenate([self.kind, other.kind]),
            np.concatenate([self.lateral_index, other.lateral_index]),
            np.concatenate([self.longitudinal_index, other.longitudinal_index]),
        )

    # -- evaluation ------------------------------------------------------------------------

    @cached_property
    def _points_cache(self) -> dict[int, np.ndarray]:
        # Per-set cache of derived coefficient arrays (the set is immutable).
        return {}

    @cached_property
    def _coordinate_major_points(self) -> np.ndarray:
        """Control points as (N * 3 * 2, 6) rows (candidate, segment, coordinate) for one matrix product."""
        return np.ascontiguousarray(np.swapaxes(self.control_points, -1, -2)).reshape(-1, DEGREE + 1)

    def _stacked_monomials(self, max_order: int) -> np.ndarray:
        """Power-basis coefficients of X .. X^(max_order) in global u: (6, (max_order + 1) * 2, N * 3).

        Entry [j, 2 o + d, 3 n + i] is the tau^j coefficient of coordinate d of the order-o
        global derivative on segment i of candidate n (chain-rule factor 3**o included, orders
        zero-padded to 6 coefficients), so one gather and one Horner pass give every order.
        The (candidate, segment) axis is last so the Horner updates run over long contiguous
        rows.
        """
        cache = self._points_cache
        if max_order not in cache:
            mono = _BERNSTEIN_TO_MONOMIAL @ self.control_points  # (N, 3, 6, 2)
            mono = mono.reshape(-1, DEGREE + 1, 2).transpose(1, 2, 0)  # (6, 2, N * 3)
            stacked = np.zeros((DEGREE + 1, max_order + 1, 2, mono.shape[-1]))
            stacked[:, 0] = mono
            # d/dtau of sum_j c_j tau^j has coefficients (j + 1) c_{j+1}; d/du = 3 d/dtau.
            factor = (N_SEGMENTS * np.arange(1, DEGREE + 1))[:, None, None]
            for order in range(1, max_order + 1):
                stacked[:-1, order] = factor * stacked[1:, order - 1]
            cache[max_order] = stacked.reshape(DEGREE + 1, -1, mono.shape[-1])
        return cache[max_order]

    def derivatives(self, u: np.ndarray, max_order: int = 3) -> list[np.ndarray]:
        """[X, X', ..., X^(max_order)] w.r.t. the global u (chain rule 3**o), each (N, k, 2); eq. (1).

        ``u`` is (k,) (same samples for every candidate) or (N, k) (one row per candidate), in
        [0, 1]. At a joint ``u = i/3`` the segment on the right is used (the values agree up to
        order 2, C2); ``u = 1`` uses the last segment.
        """
        if isinstance(max_order, bool) or not isinstance(max_order, (int, np.integer)):
            raise TypeError(f"max_order must be an integer, got {type(max_order).__name__}")
        if not 0 <= max_order <= DEGREE:
            raise ValueError(f"max_order must be in [0, {DEGREE}], got {max_order}")
        u = np.asarray(u, dtype=np.float64)
        n = len(self)
        if u.ndim == 0:
            u = u[None]
        if u.ndim > 2 or (u.ndim == 2 and u.shape[0] != n):
            raise ValueError(f"u must have shape (k,) or ({n}, k), got {u.shape}")
        if not np.isfinite(u).all() or (u.size and (u.min() < 0.0 or u.max() > 1.0)):
            raise ValueError("u must be finite and in [0, 1]")
        return self._derivatives_unchecked(u, max_order)

    def _derivatives_unchecked(self, u: np.ndarray, max_order: int) -> list[np.ndarray]:
        n = len(self)
        scaled = N_SEGMENTS * u
        seg = np.minimum(scaled.astype(np.int64), N_SEGMENTS - 1)
        tau = scaled - seg
        # Gather each sample's (candidate, segment) coefficients of all orders at once and
        # evaluate by Horner in the power basis: exact, and much cheaper than summing gathered
        # Bernstein terms (which costs one pass per basis function per order).
        rows = N_SEGMENTS * np.arange(n)[:, None] + seg  # (N, k), also for shared u (k,)
        coeffs = np.take(self._stacked_monomials(max_order), rows, axis=2)  # (6, orders * 2, N, k)
        value = coeffs[DEGREE].copy()
        for j in range(DEGREE - 1, -1, -1):
            value *= tau
            value += coeffs[j]
        value = value.reshape(max_order + 1, 2, n, -1)
        return [value[order].transpose(1, 2, 0) for order in range(max_order + 1)]  # (N, k, 2) views

    def arc_length_derivatives(self, fraction: np.ndarray, max_order: int = 3, *,
                               n_dense: int = 16) -> list[np.ndarray]:
        """[X, X', ..., X^(max_order)] w.r.t. the normalised arc length ``sigma = s / S`` (S: the candidate's
        length), at the fractions ``fraction`` (k,) in [0, 1], each (N, k, 2); ``max_order`` <= 3.

        The same curves as :meth:`derivatives`, parametrised by arc length: ``|dX/dsigma| = S`` everywhere,
        so ``|X'|`` and its derivatives are smooth across the joints, where the ``u``-parametrisation (C2 in
        ``u``) has a step in ``d^2|X'|/du^2`` that a time scaling polynomial in the path parameter cannot
        follow (docs/speed.md). ``u(sigma)`` is the inverse of the arc-length table (:meth:`nominal_timing`'s,
        ``n_dense`` nodes per segment); the derivatives are the exact chain rule at that ``u``:
        ``u_s = S / q``, ``u_ss = -S^2 q' / q^3``, ``u_sss = -S^3 (q'' q - 3 q'^2) / q^5`` with ``q = |dX/du|``.
        """
        if isinstance(max_order, bool) or not isinstance(max_order, (int, np.integer)):
            raise TypeError(f"max_order must be an integer, got {type(max_order).__name__}")
        if not 0 <= max_order <= 3:
            raise ValueError(f"max_order must be in [0, 3], got {max_order}")
        fraction = np.asarray(fraction, dtype=np.float64)
        if fraction.ndim != 1 or not np.isfinite(fraction).all() or (
                fraction.size and (fraction.min() < 0.0 or fraction.max() > 1.0)):
            raise ValueError("fraction must be a finite 1-D array in [0, 1]")
        u, total = self._u_at_arc_fraction(fraction, n_dense)
        u = np.clip(u, 0.0, 1.0)
        length = total[:, None]
        d = self._derivatives_unchecked(u, 3)
        x1, x2, x3 = d[1], d[2], d[3]
        q = np.sqrt(_dot2(x1, x1))
        q1 = _dot2(x1, x2) / q
        q2 = (_dot2(x2, x2) + _dot2(x1, x3) - q1 * q1) / q
        u1 = length / q
        u2 = -(length**2) * q1 / q**3
        u3 = -(length**3) * (q2 * q - 3.0 * q1 * q1) / q**5
        out = [d[0], x1 * u1[..., None], x2 * (u1 * u1)[..., None] + x1 * u2[..., None],
               x3 * (u1**3)[..., None] + 3.0 * x2 * (u1 * u2)[..., None] + x1 * u3[..., None]]
        return out[: max_order + 1]

    def heading_curvature(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Heading atan2(y', x') [rad] and signed curvature (x'y'' - y'x'')/|X'|^3 [1/m], each (N, k)."""
        _, d1, d2 = self.derivatives(u, max_order=2)
        heading = np.arctan2(d1[..., 1], d1[..., 0])
        cross = d1[..., 0] * d2[..., 1] - d1[..., 1] * d2[..., 0]
        curvature = cross / (d1[..., 0] ** 2 + d1[..., 1] ** 2) ** 1.5
        return heading, curvature

    def arc_length_table(self, n_dense: int = 16) -> tuple[np.ndarray, np.ndarray]:
        """Global u grid (M,) and arc length s(u) (N, M) [m]: trapezoid, n_dense nodes per segment."""
        u_grid, s, _ = self._arc_length_nodes(_check_n_dense(n_dense))
        return u_grid, s

    @cached_property
    def _arc_cache(self) -> dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]]:
        # Per-set cache of the arc-length tables by n_dense (the set is immutable; arrays read-only).
        return {}

    def _arc_length_nodes(self, n_dense: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        # Grid u (M,), s(u) (N, M) and ds/du (N, M) with M = 1 + 3 (n_dense - 1), computed once per set.
        cache = self._arc_cache
        if n_dense not in cache:
            u_grid, s, ds_du = self._arc_length_nodes_uncached(n_dense)
            cache[n_dense] = (u_grid, _readonly(s), _readonly(ds_du))
        return cache[n_dense]

    def _arc_length_nodes_uncached(self, n_dense: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        d12, u_grid = _dense_tables(n_dense)
        n = len(self)
        m = n_dense
        xy = (self._coordinate_major_points @ d12).reshape(n, N_SEGMENTS, 2, 2, m)
        first, second = xy[:, :, :, 0], xy[:, :, :, 1]  # dX/dtau, d2X/dtau2: (N, 3, 2, m)
        speed = np.sqrt(first[:, :, 0] ** 2 + first[:, :, 1] ** 2)  # (N, 3, m) = |dX/dtau|
        speed_rate = (first[:, :, 0] * second[:, :, 0] + first[:, :, 1] * second[:, :, 1]) / speed
        # Cumulative trapezoid from the running sum, h * (sum_{i<=k} f_i - f_0/2 - f_k/2), with
        # the Euler-Maclaurin end correction -h^2/12 (f'_k - f'_0), which telescopes: O(h^4)
        # instead of O(h^2) for one extra matrix product (the exact f' = X'.X''/|X'|).
        h = 1.0 / (m - 1)
        cum = np.cumsum(speed, axis=-1)
        cum -= 0.5 * (speed + speed[..., :1])
        cum *= h
        cum -= (h * h / 12.0) * (speed_rate - speed_rate[..., :1])
        seg_start = np.zeros((n, N_SEGMENTS, 1))
        np.cumsum(cum[:, :-1, -1], axis=1, out=seg_start[:, 1:, 0])
        cum += seg_start
        # The joint nodes appear twice (end of one segment, start of the next); keep one.
        s = np.concatenate([np.zeros((n, 1)), cum[..., 1:].reshape(n, -1)], axis=1)
        ds_du = N_SEGMENTS * np.concatenate([speed[:, 0, :1], speed[..., 1:].reshape(n, -1)], axis=1)
        return u_grid, s, ds_du

    def nominal_timing(self, speed: float, n_samples: int, *, n_dense: int = 16) -> NominalTiming:
        """Every candidate at constant ``speed`` [m/s] on ``n_samples`` uniform times (input of eqs. (2)-(5)).

        Arc length s(u) by a cumulative trapezoid on ``n_dense`` nodes per segment, inverted at
        the equally spaced arc lengths ``speed * t`` by cubic Hermite interpolation of u(s)
        (node slopes du/ds = 1 / |X'(u)| are exact), then X and X' evaluated exactly there.
        """
        if isinstance(speed, bool) or not isinstance(speed, (int, float, np.floating, np.integer)):
            raise TypeError(f"speed must be a real number, got {type(speed).__name__}")
        if not (math.isfinite(speed) and speed > 0.0):
            raise ValueError(f"speed must be finite and > 0 m/s, got {speed}")
        if isinstance(n_samples, bool) or not isinstance(n_samples, (int, np.integer)) or n_samples < 2:
            raise ValueError(f"n_samples must be an integer >= 2, got {n_samples!r}")
        fraction = np.linspace(0.0, 1.0, n_samples)
        u, length = self._u_at_arc_fraction(fraction, n_dense)
        position, d1 = self._derivatives_unchecked(u, 1)
        velocity = d1 * (speed / np.sqrt(d1[..., 0] ** 2 + d1[..., 1] ** 2))[..., None]
        t = fraction[None, :] * (length / speed)[:, None]
        return NominalTiming(
            t=t, u=u, position=position, velocity=velocity, arc_length=length, speed=float(speed)
        )

    def _u_at_arc_fraction(self, fraction: np.ndarray, n_dense: int) -> tuple[np.ndarray, np.ndarray]:
        """u (N, k) where each candidate has covered ``fraction`` (k,) of its arc length, and the lengths S (N,):
        the arc-length table on ``n_dense`` nodes per segment, inverted by cubic Hermite interpolation of u(s)
        (node slopes du/ds = 1 / |X'(u)| are exact)."""
        u_grid, s_table, ds_du = self._arc_length_nodes(_check_n_dense(n_dense))
        length = s_table[:, -1]
        # Normalised rows s / S in [0, 1]; the slope du/d(s/S) = S / (ds/du).
        u = _invert_monotone_rows(s_table / length[:, None], u_grid, length[:, None] / ds_du, fraction)
        return u, length


def _dot2(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise dot product of planar vectors (..., 2), as ``np.sum(a * b, axis=-1)`` without its overhead."""
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1]


def _check_n_dense(n_dense: object) -> int:
    if isinstance(n_dense, bool) or not isinstance(n_dense, (int, np.integer)) or n_dense < 2:
        raise ValueError(f"n_dense must be an integer >= 2, got {n_dense!r}")
    return int(n_dense)


def _invert_monotone_rows(
    table: np.ndarray, grid: np.ndarray, slope: np.ndarray, targets: np.ndarray
) -> np.ndarray:
    """Row-wise inverse of increasing rows ``table`` (N, M) in [0, 1] at ``targets`` (K,), cubic Hermite."""
    # Shifting row n by 2n makes the flattened table globally increasing, so one searchsorted
    # finds every bracket without a loop over candidates.
    n, m = table.shape
    base = m * np.arange(n)[:, None]
    shift = 2.0 * np.arange(n)[:, None]
    flat = (table + shift).ravel()
    pos = np.searchsorted(flat, (targets[None, :] + shift).ravel(), side="right").reshape(n, -1) - 1
    # Clamp to the row's last interval (targets 1.0 land on the last node).
    lo = np.minimum(np.maximum(pos, base), base + (m - 2))
    s0 = np.take(table, lo)
    width = np.take(table, lo + 1) - s0
    w = np.minimum(np.maximum((targets[None, :] - s0) / width, 0.0), 1.0)
    w2 = w * w
    w3 = w2 * w
    local = lo - base
    u0 = grid[local]
    u1 = grid[local + 1]
    return (
        u0
        + (3.0 * w2 - 2.0 * w3) * (u1 - u0)
        + width * ((w3 - 2.0 * w2 + w) * np.take(slope, lo) + (w3 - w2) * np.take(slope, lo + 1))
    )


# --------------------------------------------------------------------------------------------
# Generators
# --------------------------------------------------------------------------------------------


def bicycle_course_curvature(
    heading: float, steering: float, length: float = _HIGHWAY_ENV_LENGTH
) -> tuple[float, float]:
    """Course psi + beta and curvature 2 sin(beta) / L of highway-env's bicycle, beta = atan(tan(delta) / 2).

    Use it to fill ``EgoState.heading`` / ``EgoState.curvature`` from the yaw ``heading`` [rad]
    and the current steering angle ``steering`` [rad] (``length`` [m] = Vehicle.LENGTH).
    """
    if not (np.isfinite(heading) and np.isfinite(steering) and abs(steering) < 0.5 * np.pi):
        raise ValueError(f"heading must be finite and |steering| < pi/2, got {heading}, {steering}")
    if not (np.isfinite(length) and length > 0):
        raise ValueError(f"length must be finite and > 0, got {length}")
    beta = math.atan(0.5 * math.tan(steering))
    return heading + beta, 2.0 * math.sin(beta) / length


def _check_ego(ego: EgoState) -> None:
    if not isinstance(ego, EgoState):
        raise TypeError(f"ego must be an EgoState, got {type(ego).__name__}")
    values = (ego.x, ego.y, ego.heading, ego.curvature)
    if not all(math.isfinite(v) for v in values):
        raise ValueError(f"ego x, y, heading and curvature must be finite, got {values}")
    if abs(ego.heading) >= 0.5 * math.pi:
        raise ValueError(f"ego heading must be in (-pi/2, pi/2) (driving along +x), got {ego.heading}")


def _check_finite(value: float, name: str, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise TypeError(f"{name} must be a real number, got {type(value).__name__}")
    if not math.isfinite(value) or (positive and value <= 0.0):
        raise ValueError(f"{name} must be finite{' and > 0' if positive else ''}, got {value}")
    return float(value)


# Joint rule between a lane change (chord L) and the pass leg (chord r * L): parameter speed
# alpha(r) * L and tangential X'' -/+ beta(r) * L (decelerating into the pass leg, accelerating
# out of it). Found offline by grid search minimising the lane change's peak curvature subject
# to the straight pass leg keeping dx/dtau >= 0.15 * its mean (no cusp): near r >= 0.2 the
# optimum (0.6, 3.0) has peak curvature 5.42 d / L^2 (lateral shift d), 6% below the
# min-jerk 5.77 d / L^2 of the uniform (1, 0) which is used from r = 1 (equal chords, e.g. lane
# keeping). Short pass legs (r < 0.1) cannot carry a fast joint and get sharper lane changes.
_JOINT_RATIO = np.array([0.0, 0.01, 0.02, 0.03, 0.05, 0.075, 0.1, 0.15, 0.2, 1.0])
_JOINT_SPEED = np.array([0.0, 0.04, 0.1, 0.14, 0.26, 0.38, 0.48, 0.54, 0.6, 1.0])
_JOINT_ACCEL = np.array([0.0, 0.4, 1.0, 1.5, 2.6, 4.0, 4.2, 3.5, 3.0, 0.0])


def _three_segment_paths(ego: EgoState, joint_x: np.ndarray, joint_y: np.ndarray) -> np.ndarray:
    """Control points (N, 3, 6, 2) of the C2 quintic Hermite spline through the joint states (eq. (1)).

    ``joint_x``, ``joint_y`` (N, 3) are the positions of joints 1..3 (joint 0 is the ego).
    """
    n = joint_x.shape[0]
    pos = np.empty((n, N_SEGMENTS + 1, 2))
    pos[:, 0, 0] = ego.x
    pos[:, 0, 1] = ego.y
    pos[:, 1:, 0] = joint_x
    pos[:, 1:, 1] = joint_y
    chord = np.sqrt(np.sum(np.diff(pos, axis=1) ** 2, axis=-1))  # (N, 3)
    lane_change = chord[:, [0, 2]]
    ratio = chord[:, 1:2] / lane_change
    # |dX/dtau| and tangential d2X/dtau2 at joints 0..3 (module docstring and _JOINT_* above).
    speed = np.empty((n, N_SEGMENTS + 1))
    speed[:, 0] = chord[:, 0]
    speed[:, 3] = chord[:, 2]
    speed[:, 1:3] = np.interp(ratio, _JOINT_RATIO, _JOINT_SPEED) * lane_change
    along = np.zeros((n, N_SEGMENTS + 1))
    along[:, 1:3] = np.interp(ratio, _JOINT_RATIO, _JOINT_ACCEL) * lane_change * np.array([-1.0, 1.0])
    vel = np.zeros((n, N_SEGMENTS + 1, 2))
    vel[:, :, 0] = speed  # parallel to the road at the intermediate and final states
    acc = np.zeros((n, N_SEGMENTS + 1, 2))
    acc[:, :, 0] = along  # zero normal component: zero curvature there
    cos_h, sin_h = math.cos(ego.heading), math.sin(ego.heading)
    vel[:, 0, 0] = speed[:, 0] * cos_h
    vel[:, 0, 1] = speed[:, 0] * sin_h
    # kappa = (X' x X'') / |X'|^3, so the ego curvature needs a normal X'' of kappa |X'|^2.
    bend = ego.curvature * speed[:, 0] ** 2
    acc[:, 0, 0] = -bend * sin_h
    acc[:, 0, 1] = bend * cos_h
    x0, v0, a0 = pos[:, :-1], vel[:, :-1], acc[:, :-1]
    x1, v1, a1 = pos[:, 1:], vel[:, 1:], acc[:, 1:]
    # Quintic Hermite -> Bezier: p1 = x0 + v0/5, p2 = x0 + 2 v0/5 + a0/20 (mirrored at tau = 1).
    cp = np.empty((n, N_SEGMENTS, DEGREE + 1, 2))
    cp[:, :, 0] = x0
    cp[:, :, 1] = x0 + 0.2 * v0
    cp[:, :, 2] = x0 + 0.4 * v0 + 0.05 * a0
    cp[:, :, 3] = x1 - 0.4 * v1 + 0.05 * a1
    cp[:, :, 4] = x1 - 0.2 * v1
    cp[:, :, 5] = x1
    return cp


def _overtaking_joints(
    ego: EgoState, y_pass: float, y_return: float, pass_length: float, config: PrimitiveConfig,
    out_leg_scale: float = 1.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    p_idx = np.repeat(np.arange(config.P), config.Q)
    q_idx = np.tile(np.arange(config.Q), config.P)
    lane_change = config.lane_change_lengths()[q_idx]
    y_leg = y_pass + config.lateral_offsets()[p_idx]
    out_leg = out_leg_scale * lane_change
    ends = np.stack([out_leg, out_leg + pass_length, out_leg + lane_change + pass_length], axis=1)
    joint_x = ego.x + ends
    joint_y = np.stack([y_leg, y_leg, np.full_like(y_leg, y_return)], axis=1)
    return joint_x, joint_y, p_idx, q_idx


def _lane_keeping_joints(ego: EgoState, y_lane: float, length: float, reach: float | None = None
                         ) -> tuple[np.ndarray, np.ndarray]:
    """Joints of the lane-keeping path: at the lane centre after ``min(reach, length / 3)``, then straight."""
    first = length / N_SEGMENTS if reach is None else min(reach, length / N_SEGMENTS)
    joint_x = ego.x + np.array([[first, 0.5 * (first + length), length]])
    joint_y = np.full((1, N_SEGMENTS), y_lane)
    return joint_x, joint_y


def overtaking_candidates(
    ego: EgoState, y_pass: float, y_return: float, pass_length: float, config: PrimitiveConfig
) -> CandidateSet:
    """The N = P x Q perturbed overtaking candidates of section III-A / Fig. 4, index j = p*Q + q."""
    _check_ego(ego)
    y_pass = _check_finite(y_pass, "y_pass")
    y_return = _check_finite(y_return, "y_return")
    pass_length = _check_finite(pass_length, "pass_length", positive=True)
    if not isinstance(config, PrimitiveConfig):
        raise TypeError(f"config must be a PrimitiveConfig, got {type(config).__name__}")
    joint_x, joint_y, p_idx, q_idx = _overtaking_joints(ego, y_pass, y_return, pass_length, config)
    cp = _three_segment_paths(ego, joint_x, joint_y)
    return CandidateSet(cp, np.full(config.n_overtaking, OVERTAKE), p_idx, q_idx)


def lane_keeping_candidate(ego: EgoState, y_lane: float, length: float) -> CandidateSet:
    """One lane-keeping (and slow-down) candidate: to the centre ``y_lane`` within length/3, then straight."""
    _check_ego(ego)
    y_lane = _check_finite(y_lane, "y_lane")
    length = _check_finite(length, "length", positive=True)
    cp = _three_segment_paths(ego, *_lane_keeping_joints(ego, y_lane, length))
    minus = np.array([-1])
    return CandidateSet(cp, np.array([LANE_KEEP]), minus, minus)


def prompt_return_reach(speed: float, config: PrimitiveConfig) -> float:
    """Length [m] of a prompt return to a lane centre: ``LANE_KEEP_RETURN_TIME`` at ``speed``, at
    least half the shortest lane change (a near-standstill start-up gets a drivable curve), at
    most the longest."""
    lc_min, lc_max = config.lane_change_length_range
    return float(min(max(LANE_KEEP_RETURN_TIME * speed, 0.5 * lc_min), lc_max))


def prompt_lane_keeping(ego: EgoState, y_lane: float, config: PrimitiveConfig) -> CandidateSet:
    """A lane-keeping candidate (:func:`lane_keeping_candidate`) that reaches the lane centre ``y_lane``
    within :func:`prompt_return_reach` (the SLOW-DOWN fallback's path and a held lane)."""
    return lane_keeping_candidate(ego, y_lane, 3.0 * prompt_return_reach(ego.speed, config))


# Second derivatives of the quintic Hermite basis on tau in [0, 1] for the start value, slope and
# second derivative (end state zero): the lateral offset of a lane change along x in the small-angle
# model of :func:`partial_lane_change_scale`.
_HERMITE_TAU = np.linspace(0.0, 1.0, 101)
_HERMITE_D2 = np.stack([
    -60.0 * _HERMITE_TAU + 180.0 * _HERMITE_TAU**2 - 120.0 * _HERMITE_TAU**3,
    -36.0 * _HERMITE_TAU + 96.0 * _HERMITE_TAU**2 - 60.0 * _HERMITE_TAU**3,
    1.0 - 9.0 * _HERMITE_TAU + 18.0 * _HERMITE_TAU**2 - 10.0 * _HERMITE_TAU**3,
])
_LANE_CHANGE_PEAK = float(np.abs(_HERMITE_D2[0]).max())  # 5.77: peak |y''| L^2 / shift of a full change
_OUT_LEG_FRACTIONS = 40  # length fractions tried by partial_lane_change_scale, uniform on [min_fraction, 1]


def partial_lane_change_scale(
    offset: float, slope: float, curvature: float, lane_width: float, config: PrimitiveConfig, min_fraction: float
) -> float:
    """Length fraction of the lane changes out that brings the ego from its lateral state to the target lane.

    The ego is ``offset`` [m] beside the target lane centre, moving across it with ``slope`` dy/dx
    (tan of the course) and ``curvature`` [1/m]. In the small-angle model the rest of a lane change
    over a length ``L`` is the quintic Hermite curve from (offset, slope, curvature) to a passing
    leg (the lane centre plus each of the ``P`` lateral perturbations of ``config``) with zero slope
    and curvature; its peak curvature is ``max |y''|`` over the legs. The result is the
    smallest ``L / lc_min`` (``lc_min`` the shortest lane-change length of ``config``) whose peak
    curvature is within that of a full lane change of one ``lane_width`` over ``lc_min`` (or the
    start curvature, where that is sharper), clipped to
    [``min_fraction``, 1]: 1 for a lane change from rest at a lane centre (the primitives unchanged),
    sqrt(offset / lane_width) from rest part-way, longer when the ego still moves across.
    """
    values = [_check_finite(v, name) for v, name in ((offset, "offset"), (slope, "slope"), (curvature, "curvature"))]
    lane_width = _check_finite(lane_width, "lane_width", positive=True)
    min_fraction = _check_finite(min_fraction, "min_fraction", positive=True)
    if min_fraction > 1.0:
        raise ValueError(f"min_fraction must be in (0, 1], got {min_fraction}")
    if not isinstance(config, PrimitiveConfig):
        raise TypeError(f"config must be a PrimitiveConfig, got {type(config).__name__}")
    lc_min = config.lane_change_length_range[0]
    fractions = np.linspace(min_fraction, 1.0, _OUT_LEG_FRACTIONS)
    length = fractions * lc_min
    offset, h, k = values
    # The passing legs lie at the perturbation offsets around the lane centre; |y''| is convex in
    # the start offset d, so the two outermost legs bound every candidate.
    lateral = config.lateral_offsets()
    d = offset - np.array([lateral.min(), lateral.max()])
    # |y''(tau)| = |d H0'' + h L H1'' + k L^2 H2''| / L^2 for each length L (axis 0) and leg (axis 1).
    d2 = (d[None, :, None] * _HERMITE_D2[0] + (h * length)[:, None, None] * _HERMITE_D2[1]
          + (k * length**2)[:, None, None] * _HERMITE_D2[2])
    peak = np.abs(d2).max(axis=(1, 2)) / length**2
    # The start curvature is given: the curve may be as sharp as that at its start, no sharper.
    bound = max(_LANE_CHANGE_PEAK * lane_width / lc_min**2, abs(k))
    ok = peak <= bound * (1.0 + 1e-9)
    return float(fractions[np.argmax(ok)]) if ok.any() else 1.0


def candidate_family(
    ego: EgoState, y_lane: float, y_pass: float, pass_length: float, config: PrimitiveConfig,
    prompt_return: bool = False, out_leg_scale: float = 1.0,
) -> CandidateSet:
    """Lane keeping (index 0) + the N overtaking candidates back to ``y_lane`` (j -> j + 1); section III-A.

    The lane-keeping candidate reaches ``y_lane`` after a third of its length, or with
    ``prompt_return`` after ``LANE_KEEP_RETURN_TIME`` at the ego speed (at least half the shortest
    lane change, so a near-standstill start-up gets a drivable curve; at most the longest),
    however long the pass leg is. ``out_leg_scale`` in (0, 1] shortens every overtaking
    candidate's lane change out to that fraction of its lane-change length (the return keeps the
    full length; see :func:`partial_lane_change_scale`).
    """
    _check_ego(ego)
    y_lane = _check_finite(y_lane, "y_lane")
    y_pass = _check_finite(y_pass, "y_pass")
    pass_length = _check_finite(pass_length, "pass_length", positive=True)
    if not isinstance(config, PrimitiveConfig):
        raise TypeError(f"config must be a PrimitiveConfig, got {type(config).__name__}")
    keep = config.lane_keep_length
    if keep is None:
        keep = 2.0 * config.lane_change_length_range[1] + pass_length
    out_leg_scale = _check_finite(out_leg_scale, "out_leg_scale", positive=True)
    if out_leg_scale > 1.0:
        raise ValueError(f"out_leg_scale must be in (0, 1], got {out_leg_scale}")
    reach = prompt_return_reach(ego.speed, config) if prompt_return else None
    keep_x, keep_y = _lane_keeping_joints(ego, y_lane, float(keep), reach=reach)
    over_x, over_y, p_idx, q_idx = _overtaking_joints(ego, y_pass, y_lane, pass_length, config, out_leg_scale)
    # One spline build for the whole family: cheaper than building two sets and concatenating.
    cp = _three_segment_paths(ego, np.concatenate([keep_x, over_x]), np.concatenate([keep_y, over_y]))
    kind = np.concatenate([[LANE_KEEP], np.full(config.n_overtaking, OVERTAKE)])
    return CandidateSet(cp, kind, np.concatenate([[-1], p_idx]), np.concatenate([[-1], q_idx]))
