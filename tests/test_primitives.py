"""Tests of planners.primitives: the perturbed 3-segment quintic Bezier candidates (section III-A)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad

from planners.bezier import bezier_evaluate
from planners.primitives import (
    LANE_KEEP,
    OVERTAKE,
    CandidateSet,
    PrimitiveConfig,
    bicycle_course_curvature,
    candidate_family,
    class_members,
    class_of,
    lane_keeping_candidate,
    n_classes,
    overtaking_candidates,
    partial_lane_change_scale,
)
from planners.trajectory import EgoState

LANE_WIDTH = 4.0
Y_LANE, Y_PASS = 0.0, 4.0  # lane 0 and lane 1 centres (highway-env: lane i at y = 4 i)
PASS_LENGTH = 60.0

STRAIGHT = EgoState(x=0.0, y=0.0, heading=0.0, speed=15.0)
_course, _kappa = bicycle_course_curvature(0.03, 0.06)
TURNING = EgoState(x=123.4, y=0.6, heading=_course, speed=13.0, curvature=_kappa)
TURNING_AWAY = EgoState(x=-50.0, y=-0.3, heading=-0.03, speed=12.0, curvature=-0.004)
EGOS = [STRAIGHT, TURNING, TURNING_AWAY]


def _family(
    ego: EgoState = STRAIGHT, config: PrimitiveConfig | None = None, pass_length: float = PASS_LENGTH
) -> CandidateSet:
    return candidate_family(ego, Y_LANE, Y_PASS, pass_length, config or PrimitiveConfig())


def _segment_values(cands: CandidateSet, segment: int, tau: float, order: int) -> np.ndarray:
    """d^order X / du^order at local tau of one segment, straight from eq. (1)."""
    return bezier_evaluate(cands.control_points[:, segment], np.array([tau]), order)[:, 0] * 3.0**order


# ----------------------------------------------------------------------------------------------
# Geometry of each candidate
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("ego", EGOS)
@pytest.mark.parametrize("pass_length", [3.0, 20.0, 60.0, 150.0])
def test_c2_continuity_at_joints(ego: EgoState, pass_length: float) -> None:
    fam = _family(ego, pass_length=pass_length)
    for joint in (1, 2):
        for order in range(3):
            left = _segment_values(fam, joint - 1, 1.0, order)
            right = _segment_values(fam, joint, 0.0, order)
            scale = np.maximum(np.abs(left).max(axis=1, keepdims=True), 1.0)
            np.testing.assert_allclose(left / scale, right / scale, rtol=0, atol=1e-9)
        # and not trivially: the third derivative is allowed to jump, it must not be compared


@pytest.mark.parametrize("ego", EGOS)
def test_derivatives_continuous_through_joints_in_global_u(ego: EgoState) -> None:
    fam = _family(ego)
    eps = 1e-7
    for joint in (1.0 / 3.0, 2.0 / 3.0):
        left = fam.derivatives(np.array([joint - eps]), 2)
        right = fam.derivatives(np.array([joint + eps]), 2)
        for order in range(3):
            scale = np.abs(left[order]).max() + 1.0
            # an O(eps) drift is expected from the next derivative order
            np.testing.assert_allclose(left[order], right[order], rtol=0, atol=1e-4 * scale)


@pytest.mark.parametrize("ego", EGOS)
def test_start_matches_ego_pose_heading_curvature(ego: EgoState) -> None:
    fam = _family(ego)
    x, d1 = fam.derivatives(np.array([0.0]), 1)
    np.testing.assert_allclose(x[:, 0], np.broadcast_to([ego.x, ego.y], (len(fam), 2)), atol=1e-9)
    heading, curvature = fam.heading_curvature(np.array([0.0]))
    np.testing.assert_allclose(heading[:, 0], ego.heading, atol=1e-12)
    np.testing.assert_allclose(curvature[:, 0], ego.curvature, atol=1e-12)
    # |X'(0)| is 3x the chord of the first segment: proportional to its length, never degenerate
    chord = np.linalg.norm(fam.control_points[:, 0, -1] - fam.control_points[:, 0, 0], axis=-1)
    np.testing.assert_allclose(np.linalg.norm(d1[:, 0], axis=-1), 3.0 * chord, rtol=1e-12)


@pytest.mark.parametrize("ego", EGOS)
def test_joint_and_end_states_parallel_to_road_in_target_lanes(ego: EgoState) -> None:
    config = PrimitiveConfig()
    y_return = 8.0  # a return lane other than the start lane is allowed
    cands = overtaking_candidates(ego, Y_PASS, y_return, PASS_LENGTH, config)
    u = np.array([1.0 / 3.0, 2.0 / 3.0, 1.0])
    (x,) = cands.derivatives(u, 0)
    heading, curvature = cands.heading_curvature(u)
    np.testing.assert_allclose(heading, 0.0, atol=1e-12)
    np.testing.assert_allclose(curvature, 0.0, atol=1e-12)
    y_leg = Y_PASS + config.lateral_offsets()[cands.lateral_index]
    np.testing.assert_allclose(x[:, 0, 1], y_leg, atol=1e-12)
    np.testing.assert_allclose(x[:, 1, 1], y_leg, atol=1e-12)
    np.testing.assert_allclose(x[:, 2, 1], y_return, atol=1e-12)
    lane_change = config.lane_change_lengths()[cands.longitudinal_index]
    np.testing.assert_allclose(x[:, 0, 0] - ego.x, lane_change, atol=1e-9)
    np.testing.assert_allclose(x[:, 1, 0] - x[:, 0, 0], PASS_LENGTH, atol=1e-9)
    np.testing.assert_allclose(x[:, 2, 0] - x[:, 1, 0], lane_change, atol=1e-9)


@pytest.mark.parametrize("ratio", np.geomspace(0.01, 5.0, 25))
def test_paths_always_move_forward(ratio: float) -> None:
    """dx/du > 0 everywhere (no cusp, no reversal) for any pass-leg / lane-change ratio."""
    config = PrimitiveConfig(P=2, Q=2, lane_change_length_range=(40.0, 70.0))
    for ego in EGOS:
        fam = candidate_family(ego, Y_LANE, Y_PASS, ratio * 40.0, config)
        d1 = fam.derivatives(np.linspace(0.0, 1.0, 1501), 1)[1]
        assert d1[..., 0].min() > 0.0


def test_no_lateral_overshoot_from_a_centred_start() -> None:
    config = PrimitiveConfig()
    fam = _family(STRAIGHT, config)
    (x,) = fam.derivatives(np.linspace(0.0, 1.0, 3001), 0)
    lo = min(Y_LANE, Y_PASS - config.lateral_span / 2)
    hi = max(Y_LANE, Y_PASS + config.lateral_span / 2)
    assert x[..., 1].min() >= lo - 1e-9 and x[..., 1].max() <= hi + 1e-9


@pytest.mark.parametrize("ego", EGOS)
def test_candidates_stay_on_the_two_lane_road(ego: EgoState) -> None:
    # Road edges at y = -2 and y = 6; the 2 m wide ego must keep its centre within [-1, 5].
    fam = _family(ego)
    (x,) = fam.derivatives(np.linspace(0.0, 1.0, 3001), 0)
    assert x[..., 1].min() >= -1.0 and x[..., 1].max() <= 5.0


def test_candidates_are_distinct() -> None:
    fam = _family(TURNING)
    (x,) = fam.derivatives(np.linspace(0.0, 1.0, 61), 0)
    flat = x.reshape(len(fam), -1)
    gaps = np.linalg.norm(flat[:, None] - flat[None], axis=-1)
    np.fill_diagonal(gaps, np.inf)
    assert gaps.min() > 0.1


def test_default_candidates_are_drivable_at_15_mps() -> None:
    """Peak lateral acceleration |kappa| v^2 <= 4 m/s^2 at v = 15 m/s (section IV: 12-15 m/s)."""
    u = np.linspace(0.0, 1.0, 6001)
    for pass_length in (10.0, 30.0, 60.0, 100.0):
        _, kappa = _family(STRAIGHT, pass_length=pass_length).heading_curvature(u)
        peak = np.abs(kappa).max() * 15.0**2
        assert peak <= 4.0, (pass_length, peak)


# ----------------------------------------------------------------------------------------------
# Derivatives, heading and curvature against finite differences
# ----------------------------------------------------------------------------------------------


def test_global_derivatives_match_finite_differences() -> None:
    fam = _family(TURNING)
    u = np.concatenate([np.linspace(0.02, 0.31, 7), np.linspace(0.36, 0.64, 7), np.linspace(0.69, 0.98, 7)])
    h = 1e-5
    derivs = fam.derivatives(u, 3)
    minus = fam.derivatives(u - h, 2)
    plus = fam.derivatives(u + h, 2)
    for order in (1, 2, 3):
        fd = (plus[order - 1] - minus[order - 1]) / (2 * h)
        scale = np.abs(derivs[order]).max()
        np.testing.assert_allclose(derivs[order], fd, rtol=0, atol=1e-5 * scale)


def test_per_candidate_u_rows_equal_shared_u() -> None:
    fam = _family(TURNING)
    rows = np.sort(np.random.default_rng(3).random((len(fam), 17)), axis=1)
    per_row = fam.derivatives(rows, 3)
    for n in (0, 5, 80):
        shared = fam.derivatives(rows[n], 3)
        for a, b in zip(per_row, shared, strict=True):
            np.testing.assert_allclose(a[n], b[n], rtol=1e-12, atol=1e-9)


def test_heading_matches_atan2_of_finite_differences() -> None:
    fam = _family(TURNING)
    u = np.linspace(0.01, 0.99, 50)
    h = 1e-6
    heading, _ = fam.heading_curvature(u)
    (xp,) = fam.derivatives(u + h, 0)
    (xm,) = fam.derivatives(u - h, 0)
    delta = xp - xm
    np.testing.assert_allclose(heading, np.arctan2(delta[..., 1], delta[..., 0]), atol=1e-7)


def test_curvature_matches_heading_change_per_arc_length() -> None:
    fam = _family(TURNING)
    u = np.linspace(0.01, 0.99, 40)
    h = 1e-5
    _, kappa = fam.heading_curvature(u)
    hp, _ = fam.heading_curvature(u + h)
    hm, _ = fam.heading_curvature(u - h)
    speed = np.linalg.norm(fam.derivatives(u, 1)[1], axis=-1)  # ds/du
    np.testing.assert_allclose(kappa, (hp - hm) / (2 * h) / speed, atol=1e-7)


# ----------------------------------------------------------------------------------------------
# Perturbation grid, ordering and classes
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("p", "q", "total"), [(4, 5, 21), (5, 8, 41), (6, 10, 61), (8, 10, 81)])
def test_family_sizes_match_table_one(p: int, q: int, total: int) -> None:
    config = PrimitiveConfig(P=p, Q=q)
    assert config.n_family == total
    fam = _family(config=config)
    assert len(fam) == total and fam.control_points.shape == (total, 3, 6, 2)


def test_index_ordering_p_times_q_plus_q() -> None:
    config = PrimitiveConfig(P=5, Q=8)
    cands = overtaking_candidates(STRAIGHT, Y_PASS, Y_LANE, PASS_LENGTH, config)
    j = np.arange(config.n_overtaking)
    np.testing.assert_array_equal(cands.lateral_index, j // config.Q)
    np.testing.assert_array_equal(cands.longitudinal_index, j % config.Q)
    assert np.all(cands.kind == OVERTAKE)


def test_family_puts_lane_keeping_first() -> None:
    config = PrimitiveConfig(P=4, Q=5)
    fam = _family(TURNING, config)
    over = overtaking_candidates(TURNING, Y_PASS, Y_LANE, PASS_LENGTH, config)
    assert fam.kind[0] == LANE_KEEP and np.all(fam.kind[1:] == OVERTAKE)
    assert fam.lateral_index[0] == -1 and fam.longitudinal_index[0] == -1
    np.testing.assert_allclose(fam.control_points[1:], over.control_points, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(fam.lateral_index[1:], over.lateral_index)
    keep = lane_keeping_candidate(TURNING, Y_LANE, 2 * 70.0 + PASS_LENGTH)
    np.testing.assert_allclose(fam.control_points[0], keep.control_points[0], atol=1e-12)


def test_perturbations_are_uniform() -> None:
    config = PrimitiveConfig(P=6, Q=10, lateral_span=1.2, lane_change_length_range=(35.0, 80.0))
    offsets = config.lateral_offsets()
    lengths = config.lane_change_lengths()
    np.testing.assert_allclose(np.diff(offsets), 1.2 / 5)
    np.testing.assert_allclose([offsets[0], offsets[-1]], [-0.6, 0.6])
    np.testing.assert_allclose(np.diff(lengths), 45.0 / 9)
    np.testing.assert_allclose([lengths[0], lengths[-1]], [35.0, 80.0])
    # and the generated joints realise them
    cands = overtaking_candidates(STRAIGHT, Y_PASS, Y_LANE, PASS_LENGTH, config)
    first_joint = cands.control_points[:, 0, -1]
    np.testing.assert_allclose(np.unique(first_joint[:, 1].round(9)), Y_PASS + offsets)
    np.testing.assert_allclose(np.unique(first_joint[:, 0].round(9)), lengths)
    np.testing.assert_array_equal(PrimitiveConfig(P=1, Q=1).lateral_offsets(), [0.0])


def test_class_helpers_partition_adjacent_indices() -> None:
    n = 80
    for m in (1, 3, 5, 10, 80):
        classes = class_of(np.arange(n), m)
        np.testing.assert_array_equal(classes, np.arange(n) // m)
        members = [class_members(c, m, n) for c in range(n_classes(m, n))]
        np.testing.assert_array_equal(np.concatenate(members), np.arange(n))
        for c, mem in enumerate(members):
            assert np.all(class_of(mem, m) == c) and np.all(np.diff(mem) == 1)
    assert n_classes(3, 80) == 27 and len(class_members(26, 3, 80)) == 2
    assert class_of(7, 5) == 1 and isinstance(class_of(7, 5), int)


def test_class_helpers_reject_bad_input() -> None:
    with pytest.raises(ValueError, match="class c"):
        class_members(16, 5, 80)
    with pytest.raises(ValueError, match="class c"):
        class_members(-1, 5, 80)
    with pytest.raises(ValueError, match="m"):
        class_of(3, 0)
    with pytest.raises(ValueError, match="index"):
        class_of(-1, 4)
    with pytest.raises(TypeError, match="index"):
        class_of(np.array([1.5]), 4)
    with pytest.raises(ValueError, match="n_candidates"):
        n_classes(4, 0)


# ----------------------------------------------------------------------------------------------
# Lane keeping, set operations
# ----------------------------------------------------------------------------------------------


def test_lane_keeping_candidate_converges_to_lane_centre() -> None:
    keep = lane_keeping_candidate(TURNING, 0.0, 90.0)
    assert len(keep) == 1 and keep.kind[0] == LANE_KEEP
    u = np.linspace(1.0 / 3.0, 1.0, 50)
    (x,) = keep.derivatives(u, 0)
    heading, curvature = keep.heading_curvature(u)
    np.testing.assert_allclose(x[0, :, 1], 0.0, atol=1e-12)
    np.testing.assert_allclose(heading, 0.0, atol=1e-12)
    np.testing.assert_allclose(curvature, 0.0, atol=1e-12)
    np.testing.assert_allclose(x[0, -1, 0], TURNING.x + 90.0, atol=1e-9)


def test_subset_and_concatenate() -> None:
    fam = _family(config=PrimitiveConfig(P=4, Q=5))
    sub = fam.subset([3, 1, 20])
    assert len(sub) == 3
    np.testing.assert_array_equal(sub.control_points[1], fam.control_points[1])
    mask = fam.kind == OVERTAKE
    assert len(fam.subset(mask)) == 20
    assert len(fam.subset(np.array([], dtype=int))) == 0
    both = sub.concatenate(fam)
    assert len(both) == 24 and both.kind[3] == LANE_KEEP
    with pytest.raises(ValueError, match="out of range"):
        fam.subset([21])
    with pytest.raises(ValueError, match="mask"):
        fam.subset(np.ones(3, dtype=bool))
    with pytest.raises(TypeError):
        fam.subset([0.5])
    with pytest.raises(TypeError):
        fam.concatenate("x")  # type: ignore[arg-type]
    with pytest.raises(ValueError):
        fam.control_points[0, 0, 0, 0] = 1.0  # read-only


def test_candidate_set_validates_shapes() -> None:
    with pytest.raises(ValueError, match="control_points"):
        CandidateSet(np.zeros((2, 3, 5, 2)), np.ones(2, int), np.zeros(2, int), np.zeros(2, int))
    with pytest.raises(ValueError, match="kind"):
        CandidateSet(np.zeros((2, 3, 6, 2)), np.ones(3, int), np.zeros(2, int), np.zeros(2, int))
    with pytest.raises(ValueError, match="kind"):
        CandidateSet(np.zeros((2, 3, 6, 2)), np.full(2, 7), np.zeros(2, int), np.zeros(2, int))


def test_derivative_inputs_validated() -> None:
    fam = _family()
    with pytest.raises(ValueError, match="u"):
        fam.derivatives(np.array([1.2]))
    with pytest.raises(ValueError, match="u"):
        fam.derivatives(np.zeros((3, 4)))
    with pytest.raises(ValueError, match="max_order"):
        fam.derivatives(np.array([0.5]), 6)


# ----------------------------------------------------------------------------------------------
# Nominal timing (input of the velocity obstacle)
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("ego", EGOS)
def test_nominal_timing_runs_at_the_given_speed(ego: EgoState) -> None:
    fam = _family(ego)
    speed = 13.5
    for k in (30, 200):
        nt = fam.nominal_timing(speed, k)
        assert nt.t.shape == nt.u.shape == (len(fam), k)
        assert nt.position.shape == nt.velocity.shape == (len(fam), k, 2)
        fd_speed = np.linalg.norm(np.diff(nt.position, axis=1), axis=-1) / np.diff(nt.t, axis=1)
        np.testing.assert_allclose(fd_speed, speed, rtol=2e-3)
        np.testing.assert_allclose(np.linalg.norm(nt.velocity, axis=-1), speed, rtol=1e-12)
    np.testing.assert_allclose(nt.t[:, 0], 0.0)
    np.testing.assert_allclose(nt.t[:, -1], nt.arc_length / speed)
    np.testing.assert_allclose(nt.u[:, [0, -1]], np.broadcast_to([0.0, 1.0], (len(fam), 2)), atol=1e-12)
    assert np.all(np.diff(nt.u, axis=1) > 0)
    np.testing.assert_allclose(nt.position[:, 0], np.broadcast_to([ego.x, ego.y], (len(fam), 2)), atol=1e-9)


def test_nominal_velocity_is_along_the_path() -> None:
    nt = _family(TURNING).nominal_timing(15.0, 400)
    chord = np.diff(nt.position, axis=1)
    mid_velocity = 0.5 * (nt.velocity[:, 1:] + nt.velocity[:, :-1])
    cos = np.sum(chord * mid_velocity, axis=-1) / (
        np.linalg.norm(chord, axis=-1) * np.linalg.norm(mid_velocity, axis=-1)
    )
    assert cos.min() > 1 - 1e-6


def _quadrature_arc_length(fam: CandidateSet, n: int, u_end: float = 1.0, epsabs: float = 1e-10) -> float:
    """Arc length of candidate n from u = 0 to ``u_end``: adaptive quadrature of |dX/du|, piecewise over the
    segments (smooth within each)."""
    def speed(u: float) -> float:
        return float(np.linalg.norm(fam.derivatives(np.array([u]), 1)[1][n, 0]))

    edges = [0.0] + [b for b in (1 / 3, 2 / 3) if b < u_end] + [u_end]
    return sum(quad(speed, a, b, epsabs=epsabs, epsrel=1e-12)[0] for a, b in zip(edges[:-1], edges[1:], strict=True))


def test_arc_length_matches_adaptive_quadrature() -> None:
    fam = _family(TURNING, pass_length=25.0)
    nt = fam.nominal_timing(15.0, 10)
    for n in (0, 1, 37, 80):
        np.testing.assert_allclose(nt.arc_length[n], _quadrature_arc_length(fam, n), rtol=1e-6)


def test_arc_length_derivatives_parametrise_the_same_curve_by_normalised_arc_length() -> None:
    """X(sigma) lies at arc length sigma * S (adaptive quadrature of |dX/du| up to the inverted u),
    |dX/dsigma| is the curve's length everywhere (quadrature), and each derivative matches central
    differences of the order below (away from the joints, where the third derivative has its step)."""
    fam = _family(TURNING, pass_length=25.0)
    S = fam.arc_length_table()[1][:, -1]
    sigma = np.concatenate([np.linspace(0.0, 1.0, 41), [0.123, 0.5, 0.877]])
    X, X1, X2, X3 = fam.arc_length_derivatives(sigma, 3)
    u_all = np.linspace(0.0, 1.0, 30001)
    for n in (0, 37):
        dense = fam.derivatives(u_all, 0)[0][n]
        for k in (7, 20, 33, 41, 43):
            # the u of each sample: nearest point of a dense sampling, refined by Newton on the projection
            u_k = u_all[np.argmin(np.linalg.norm(dense - X[n, k], axis=-1))]
            for _ in range(3):
                p0, p1 = (d[n, 0] for d in fam.derivatives(np.array([u_k]), 1))
                u_k = float(np.clip(u_k - (p0 - X[n, k]) @ p1 / (p1 @ p1), 0.0, 1.0))
            arc = _quadrature_arc_length(fam, n, u_k, epsabs=1e-9)
            assert arc == pytest.approx(sigma[k] * S[n], abs=1e-5 * S[n])
        # |dX/dsigma| is the candidate's length: the exact one, by quadrature over the three segments
        np.testing.assert_allclose(np.linalg.norm(X1[n], axis=-1), _quadrature_arc_length(fam, n), rtol=1e-6)
    inner = np.concatenate([np.linspace(0.03, 0.2, 6), np.linspace(0.45, 0.55, 4), np.linspace(0.8, 0.97, 6)])
    h = 1e-6
    at, lo, hi = (fam.arc_length_derivatives(x, 3) for x in (inner, inner - h, inner + h))
    for order in (1, 2, 3):
        fd = (hi[order - 1] - lo[order - 1]) / (2 * h)
        np.testing.assert_allclose(at[order], fd, rtol=0, atol=2e-3 * np.abs(at[order]).max())


def test_arc_length_derivatives_reject_bad_input() -> None:
    fam = _family()
    for bad in (np.array([[0.5]]), np.array([-0.1, 0.5]), np.array([0.5, 1.1]), np.array([np.nan])):
        with pytest.raises(ValueError, match="fraction"):
            fam.arc_length_derivatives(bad)
    for order in (4, -1):
        with pytest.raises(ValueError, match="max_order"):
            fam.arc_length_derivatives(np.array([0.5]), order)
    for order in (1.5, True):
        with pytest.raises(TypeError, match="max_order"):
            fam.arc_length_derivatives(np.array([0.5]), order)


def test_nominal_timing_rejects_bad_input() -> None:
    fam = _family()
    with pytest.raises(ValueError, match="speed"):
        fam.nominal_timing(0.0, 30)
    with pytest.raises(ValueError, match="speed"):
        fam.nominal_timing(float("nan"), 30)
    with pytest.raises(ValueError, match="n_samples"):
        fam.nominal_timing(10.0, 1)
    with pytest.raises(ValueError, match="n_dense"):
        fam.nominal_timing(10.0, 30, n_dense=1)


# ----------------------------------------------------------------------------------------------
# Configuration and generator input validation
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"P": 0}, "P"),
        ({"P": 101}, "P"),
        ({"P": 2.0}, "P"),
        ({"P": True}, "P"),
        ({"Q": 0}, "Q"),
        ({"lateral_span": -0.1}, "lateral_span"),
        ({"lateral_span": 4.5}, "lateral_span"),
        ({"lateral_span": 0.0}, "lateral_span"),
        ({"lane_change_length_range": (60.0, 40.0)}, "lane_change_length_range"),
        ({"lane_change_length_range": (0.0, 40.0)}, "lane_change_length_range"),
        ({"lane_change_length_range": (50.0, 50.0)}, "lane_change_length_range"),
        ({"lane_change_length_range": 50.0}, "lane_change_length_range"),
        ({"lane_keep_length": 0.0}, "lane_keep_length"),
    ],
)
def test_bad_config_raises_naming_the_field(kwargs: dict, field: str) -> None:
    with pytest.raises(ValueError, match=field):
        PrimitiveConfig(**kwargs)


def test_degenerate_but_valid_configs() -> None:
    config = PrimitiveConfig(P=1, Q=1, lateral_span=0.0, lane_change_length_range=(50.0, 50.0))
    cands = overtaking_candidates(STRAIGHT, Y_PASS, Y_LANE, PASS_LENGTH, config)
    assert len(cands) == 1
    np.testing.assert_allclose(cands.control_points[0, 0, -1], [50.0, Y_PASS])


def test_generator_inputs_validated() -> None:
    config = PrimitiveConfig(P=2, Q=2)
    with pytest.raises(ValueError, match="pass_length"):
        overtaking_candidates(STRAIGHT, Y_PASS, Y_LANE, 0.0, config)
    with pytest.raises(ValueError, match="y_pass"):
        overtaking_candidates(STRAIGHT, float("nan"), Y_LANE, PASS_LENGTH, config)
    with pytest.raises(ValueError, match="heading"):
        overtaking_candidates(EgoState(0.0, 0.0, 2.0, 10.0), Y_PASS, Y_LANE, PASS_LENGTH, config)
    with pytest.raises(TypeError, match="ego"):
        overtaking_candidates((0.0, 0.0), Y_PASS, Y_LANE, PASS_LENGTH, config)  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="config"):
        candidate_family(STRAIGHT, Y_LANE, Y_PASS, PASS_LENGTH, {"P": 2})  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="length"):
        lane_keeping_candidate(STRAIGHT, Y_LANE, -1.0)


def test_bicycle_course_and_curvature_match_integrated_model() -> None:
    """Against an Euler integration of highway-env's kinematic bicycle at constant steering."""
    heading, steering, speed, length, dt = 0.1, 0.08, 14.0, 5.0, 1e-4
    course, kappa = bicycle_course_curvature(heading, steering, length)
    beta = math.atan(0.5 * math.tan(steering))
    steps = 20000
    psi = heading + np.arange(steps) * dt * speed * math.sin(beta) / (length / 2)
    vel = speed * np.stack([np.cos(psi + beta), np.sin(psi + beta)], axis=1)
    pos = np.cumsum(vel * dt, axis=0)
    assert math.isclose(course, math.atan2(vel[0, 1], vel[0, 0]), abs_tol=1e-12)
    # curvature from the circle through three far-apart points of the integrated path
    a, b, c = pos[0], pos[steps // 2], pos[-1]
    area2 = abs((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))
    circum = np.linalg.norm(b - a) * np.linalg.norm(c - b) * np.linalg.norm(c - a) / (2.0 * area2)
    assert math.isclose(kappa, 1.0 / circum, rel_tol=1e-3)


@pytest.mark.parametrize("speed,reach", [(0.1, 20.0), (10.0, 25.0), (15.0, 37.5), (30.0, 70.0)])
def test_prompt_return_lane_keeping_reaches_the_lane_within_the_return_time(speed, reach) -> None:
    """candidate_family(prompt_return=True): lane keeping is on the lane centre LANE_KEEP_RETURN_TIME
    (2.5 s) at the ego speed ahead (at least half the shortest lane change, 20 m, so a start-up from
    standstill gets a drivable curve; at most the longest, 70 m), not after a third of a
    pass leg of hundreds of metres; the overtaking candidates do not change."""
    ego = EgoState(x=10.0, y=2.0, heading=0.0, speed=speed)
    config = PrimitiveConfig()
    slow = candidate_family(ego, Y_LANE, Y_PASS, 600.0, config)
    prompt = candidate_family(ego, Y_LANE, Y_PASS, 600.0, config, prompt_return=True)
    np.testing.assert_array_equal(slow.control_points[1:], prompt.control_points[1:])
    u = np.linspace(0.0, 1.0, 4001)
    (xy_prompt,) = prompt.subset([0]).derivatives(u, 0)
    (xy_slow,) = slow.subset([0]).derivatives(u, 0)
    on_lane = np.abs(xy_prompt[0, :, 1] - Y_LANE) < 1e-9
    first = xy_prompt[0, np.argmax(on_lane), 0] - ego.x
    assert first == pytest.approx(reach, abs=0.5) and on_lane[np.argmax(on_lane):].all()
    assert np.abs(xy_slow[0, xy_slow[0, :, 0] < ego.x + 150.0, 1] - Y_LANE).min() > 0.05  # the slow drift


# ----------------------------------------------------------------------------------------------
# Partial lane change out (extensions.partial_lane_change)
# ----------------------------------------------------------------------------------------------


def _out_leg_peak_curvature(fam: CandidateSet) -> np.ndarray:
    """Peak |curvature| of each overtaking candidate's lane change out (segment 1), on a fine grid."""
    _, kappa = fam.subset(np.flatnonzero(fam.kind == OVERTAKE)).heading_curvature(np.linspace(0.0, 1.0 / 3.0, 801))
    return np.abs(kappa).max(axis=1)


def test_out_leg_scale_one_is_the_paper_family_and_a_fraction_shortens_only_the_lane_change_out() -> None:
    config = PrimitiveConfig()
    full = _family(TURNING, config)
    np.testing.assert_array_equal(
        candidate_family(TURNING, Y_LANE, Y_PASS, PASS_LENGTH, config, out_leg_scale=1.0).control_points,
        full.control_points)
    short = candidate_family(TURNING, Y_LANE, Y_PASS, PASS_LENGTH, config, out_leg_scale=0.4)
    lengths = config.lane_change_lengths()[short.longitudinal_index[1:]]
    joints = short.control_points[1:, :, -1, 0] - TURNING.x  # x of joints 1..3
    np.testing.assert_allclose(joints[:, 0], 0.4 * lengths)
    np.testing.assert_allclose(joints[:, 1] - joints[:, 0], PASS_LENGTH)
    np.testing.assert_allclose(joints[:, 2] - joints[:, 1], lengths)
    np.testing.assert_array_equal(short.control_points[0], full.control_points[0])  # lane keeping unchanged
    for bad in (0.0, -0.5, 1.5, math.nan):
        with pytest.raises(ValueError, match="out_leg_scale"):
            candidate_family(TURNING, Y_LANE, Y_PASS, PASS_LENGTH, config, out_leg_scale=bad)


def test_partial_lane_change_scale_is_one_from_a_lane_centre_and_the_square_root_of_the_share_from_rest() -> None:
    """From rest the peak curvature of a change over L grows with shift / L^2: a change of a share f
    of the lane width (to the farthest passing leg) is as gentle over sqrt(f) of the length."""
    config = PrimitiveConfig()
    half_span = 0.5 * config.lateral_span
    assert partial_lane_change_scale(-LANE_WIDTH, 0.0, 0.0, LANE_WIDTH, config, 0.3) == 1.0
    step = 0.7 / 39  # the fraction grid of [0.3, 1]
    for offset in (0.3, 1.0, 2.0, -1.5):
        expected = math.sqrt((abs(offset) + half_span) / LANE_WIDTH)
        got = partial_lane_change_scale(offset, 0.0, 0.0, LANE_WIDTH, config, 0.3)
        assert expected <= got <= expected + step
    # Still moving away from the passing lane needs a longer change; towards it a shorter one.
    at_rest = partial_lane_change_scale(1.0, 0.0, 0.0, LANE_WIDTH, config, 0.3)
    assert partial_lane_change_scale(1.0, 0.05, 0.0, LANE_WIDTH, config, 0.3) > at_rest
    assert partial_lane_change_scale(1.0, -0.02, 0.0, LANE_WIDTH, config, 0.3) < at_rest
    assert partial_lane_change_scale(0.0, 0.0, 0.0, LANE_WIDTH, config, 0.5) >= 0.5  # the floor


def test_a_partial_lane_change_out_is_never_sharper_than_a_full_one() -> None:
    """Property, on the real C2 candidates (not the small-angle model): over random lateral states
    near and in the passing lane, every shortened lane change out peaks at no more curvature than
    the full lane change from the home-lane centre (or the ego's own start curvature)."""
    config = PrimitiveConfig()
    rng = np.random.default_rng(7)
    shortened = 0
    for _ in range(150):
        pass_length = float(rng.uniform(10.0, 120.0))
        full = _out_leg_peak_curvature(_family(STRAIGHT, config, pass_length)).max()
        ego = EgoState(x=0.0, y=Y_PASS + float(rng.uniform(-1.5, 4.0)), heading=float(rng.uniform(-0.15, 0.15)),
                       speed=15.0, curvature=float(rng.uniform(-0.01, 0.01)))
        scale = partial_lane_change_scale(ego.y - Y_PASS, math.tan(ego.heading), ego.curvature, LANE_WIDTH,
                                          config, 0.3)
        if scale == 1.0:
            continue
        shortened += 1
        fam = candidate_family(ego, Y_LANE, Y_PASS, pass_length, config, out_leg_scale=scale)
        assert _out_leg_peak_curvature(fam).max() <= max(full, abs(ego.curvature)) * (1.0 + 1e-6)
    assert shortened > 60


def test_partial_lane_change_scale_rejects_bad_input() -> None:
    config = PrimitiveConfig()
    with pytest.raises(ValueError, match="min_fraction"):
        partial_lane_change_scale(1.0, 0.0, 0.0, LANE_WIDTH, config, 1.5)
    with pytest.raises(ValueError, match="offset"):
        partial_lane_change_scale(math.nan, 0.0, 0.0, LANE_WIDTH, config, 0.3)
    with pytest.raises(ValueError, match="lane_width"):
        partial_lane_change_scale(1.0, 0.0, 0.0, 0.0, config, 0.3)
    with pytest.raises(TypeError, match="config"):
        partial_lane_change_scale(1.0, 0.0, 0.0, LANE_WIDTH, {"P": 8}, 0.3)  # type: ignore[arg-type]
