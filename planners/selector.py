"""The learned primitive selector (sections III-B and III-C): an RBF support vector machine maps
the paper's feature vector to a class of ``m`` adjacent overtaking candidates, and the planner
searches that class (``m << N`` candidates through the velocity obstacle) instead of all N.

Class layout (III-B). The ``N = P * Q`` overtaking candidates (index ``j = p * Q + q``, family
index ``j + 1``; :mod:`planners.primitives`) are split into ``c = ceil(N / m)`` classes of ``m``
adjacent candidates, class ``k = {k m, ..., k m + m - 1}`` (:func:`planners.primitives.class_members`).
With the default ``m = Q = 10`` a class is one lateral offset ``p`` of the passing leg with all
``Q`` lane-change lengths. One extra label ``c`` (:attr:`ClassLayout.none_label`) means "no
overtaking candidate is admissible" (SLOW-DOWN / FOLLOW-LANE situations): the planner calls the
selector at every replan, and most replans of a blocked or finished pass have no feasible
candidate, so learning that case is what keeps those replans from widening to all N.

Label of a scenario: the class of the optimal overtaking candidate of the exhaustive search
(:attr:`planners.search.CandidateEvaluation.best_overtake`: feasible, ``s_res`` closest to 1,
ties to the lowest index), or ``none_label`` when no candidate is feasible (:func:`optimal_labels`).

Widening (III-C: "one is not guaranteed collision avoidance over these m trajectories"). For a
predicted class ``k`` the searched tiers are: class ``k`` -> classes ``k-1 .. k+1`` -> all N
(:meth:`ClassLayout.tiers`). The selector is stateless: :func:`search_tiers` returns the tiers of
one prediction, and the planner's search (:func:`planners.search.evaluate_situation`) evaluates
tier 0 and widens one tier at a time while no overtaking candidate is feasible, counting each
widening in ``planner.widenings``.
A predicted ``none`` searches the best-ranked overtaking class and widens the same way (its
neighbours, then all N): a ``none`` predicted at every replan of a pass that has become possible,
e.g. after oncoming traffic went by, must not keep the ego behind the front vehicle to the time
limit. The full search of a blocked replan costs VO evaluations only (nothing is admissible, so
nothing is time-scaled); measured +6 % CPU on dense against stopping at the neighbours.
Widening is skipped where it cannot change the plan: no vehicle to pass or one not slower than
the cruise speed (the planner then rejects every overtaking candidate whatever the subset, see
``planners.search.pass_length``), or a cycle whose decision does not depend on feasibility (no
front vehicle detected, an oncoming one, SYSTEM-STOP, or a pass already completed; Fig. 3).

Model. Training (:mod:`planners.selector_training`, ``./run.sh bench-cli svm-train``) fits
sklearn's ``Pipeline(StandardScaler(), SVC(kernel="rbf"))``; the shipped file stores the fitted
arrays (scaler mean/scale, support vectors, dual coefficients, intercepts, gamma) as a ``.npz``
read with ``allow_pickle=False``, not a pickled estimator, so loading a model file never
executes code, needs numpy only and survives sklearn upgrades. :class:`RbfSvm` evaluates
libsvm's one-vs-one decision (``K = exp(-gamma |x - sv|^2)``, one kernel row for all pairs) in a
few tens of microseconds; tests check it against sklearn's ``predict``/``decision_function``.
Metadata (``svm_selector.json``) records the feature layout, class layout and primitive grid;
:meth:`SvmPrimitiveSelector.load` raises ``ValueError`` when they do not match the planner.
"""

from __future__ import annotations

import json
import math
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from planners.config import PlannerConfig
from planners.primitives import OVERTAKE, CandidateSet, PrimitiveConfig, class_members, n_classes
from planners.screening import overtake_admissible

__all__ = [
    "DATA_DIR",
    "DEFAULT_MODEL_PATH",
    "FEATURE_SETS",
    "ClassLayout",
    "RbfSvm",
    "SvmPrimitiveSelector",
    "family_context",
    "selector_features",
    "lane_features",
    "feature_count",
    "overtake_feasible",
    "optimal_labels",
    "metadata_path",
    "load_model_arrays",
    "load_selector",
    "save_model_arrays",
    "search_tiers",
]

DATA_DIR = Path(__file__).resolve().parent / "data"
"""Where the shipped model lives (package data ``planners/data/*``)."""
DEFAULT_MODEL_PATH = DATA_DIR / "svm_selector.npz"
"""The shipped selector (plain arrays, ``numpy.load(allow_pickle=False)``); its metadata is the ``.json`` beside it."""
MODEL_FORMAT = "rbf-svm-ovo-arrays/1"
"""Version tag of the stored arrays (see :meth:`RbfSvm.to_arrays`)."""

FEATURE_SETS = ("paper", "paper+lane", "lanes", "lanes+a0")
"""``paper``: the 4n+1 values of III-B. ``paper+lane``: those plus the ego's lateral offset from
the home lane, the side of the passing lane and the ego's course, read from the candidate family
(the paper's relative positions do not say which lane the ego is in, which matters mid-manoeuvre).
``lanes``: the same information re-sorted by lane (:func:`lane_features`): nearest vehicle ahead
and behind in the home lane and in the passing lane (plus the second one ahead there, which
cuts the passing window), each as gap and speed relative to the ego, with V_0 and the context.
``lanes+a0``: ``lanes`` plus the ego's last commanded acceleration, where the time scaling starts
(eq. 13's a0): whether a candidate's time scaling is feasible, hence the label, depends on it."""
N_CONTEXT = 3
"""Length of :func:`family_context`."""
N_LANE_FEATURES = 4 + 2 * 5
"""Length of :func:`lane_features`."""


# --------------------------------------------------------------------------------------------
# Class layout and labels (III-B)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ClassLayout:
    """c = ceil(P Q / m) classes of m adjacent overtaking candidates plus the ``none`` label (III-B)."""

    P: int = 8
    Q: int = 10
    m: int = 10

    def __post_init__(self) -> None:
        PrimitiveConfig(P=self.P, Q=self.Q)  # validates P, Q
        if isinstance(self.m, bool) or not isinstance(self.m, (int, np.integer)) or not 1 <= self.m <= self.P * self.Q:
            raise ValueError(f"ClassLayout.m must be an integer in [1, P*Q = {self.P * self.Q}], got {self.m!r}")

    @classmethod
    def for_primitives(cls, primitives: PrimitiveConfig, m: int) -> ClassLayout:
        """The layout of m adjacent candidates over ``primitives``' P x Q grid."""
        return cls(P=primitives.P, Q=primitives.Q, m=m)

    @property
    def n_overtaking(self) -> int:
        """N = P * Q overtaking candidates."""
        return self.P * self.Q

    @property
    def c(self) -> int:
        """Number of overtaking classes ceil(N / m)."""
        return n_classes(self.m, self.n_overtaking)

    @property
    def none_label(self) -> int:
        """Label of "no overtaking candidate is feasible" (= c)."""
        return self.c

    @property
    def n_labels(self) -> int:
        """c overtaking classes + the none label."""
        return self.c + 1

    def class_of(self, j: np.ndarray | int) -> np.ndarray | int:
        """Class of overtaking index j (``j // m``); -1 (no candidate) maps to the none label."""
        j = np.asarray(j)
        out = np.where(j < 0, self.none_label, j // self.m)
        return int(out) if out.ndim == 0 else out

    def members(self, k: int) -> np.ndarray:
        """Overtaking indices of class k (III-B)."""
        return class_members(int(k), self.m, self.n_overtaking)

    def tiers(self, k: int) -> list[np.ndarray]:
        """Family indices searched at each widening level for predicted class k: k, then k-1..k+1, then all (III-C).

        Levels that add nothing (e.g. the neighbours when c <= 2) are dropped, so every level is
        strictly larger than the one before. Family index = overtaking index + 1 (0 is lane keeping,
        which the planner always adds).
        """
        if not 0 <= k < self.c:
            raise ValueError(f"class k must be in [0, {self.c - 1}], got {k}")
        own = self.members(k)
        near = np.arange(max(k - 1, 0) * self.m, min((k + 2) * self.m, self.n_overtaking))
        levels = [own, near, np.arange(self.n_overtaking)]
        out = [levels[0] + 1]
        for level in levels[1:]:
            if len(level) > len(out[-1]):
                out.append(level + 1)
        return out

    def to_dict(self) -> dict[str, int]:
        """P, Q, m, N and c for the model metadata."""
        return {"P": self.P, "Q": self.Q, "m": self.m, "N": self.n_overtaking, "c": self.c}


def overtake_feasible(s_res: np.ndarray, nominal_speed: float | np.ndarray, front_speed: float | np.ndarray,
                      config: PlannerConfig, running_overtake: bool | np.ndarray = False) -> np.ndarray:
    """Feasible overtaking candidates (M, N) by the planner's rule (:func:`planners.policy.overtake_admissible`;
    ``running_overtake`` per row selects the continuing pass's speed margin)."""
    return overtake_admissible(s_res, nominal_speed, front_speed, config, running_overtake)


def _best_index(s_res: np.ndarray, feasible: np.ndarray) -> np.ndarray:
    """Per row, the feasible index with s_res closest to 1, lowest on ties (eq. III-D); -1 if none."""
    dist = np.where(feasible & ~np.isnan(s_res), np.abs(s_res - 1.0), np.inf)
    best = np.argmin(dist, axis=-1)
    return np.where(np.isfinite(np.min(dist, axis=-1)), best, -1)


def optimal_labels(s_res: np.ndarray, feasible: np.ndarray, layout: ClassLayout) -> np.ndarray:
    """Label (M,) of each scenario: class of the exhaustive optimum, or ``none_label`` (III-B)."""
    s_res = np.atleast_2d(np.asarray(s_res, dtype=float))
    feasible = np.atleast_2d(np.asarray(feasible, dtype=bool))
    if s_res.shape != feasible.shape or s_res.shape[-1] != layout.n_overtaking:
        raise ValueError(f"s_res and feasible must both have shape (M, {layout.n_overtaking}), "
                         f"got {s_res.shape}, {feasible.shape}")
    return np.asarray(layout.class_of(_best_index(s_res, feasible)))


# --------------------------------------------------------------------------------------------
# Features (III-B)
# --------------------------------------------------------------------------------------------


def family_context(family: CandidateSet) -> np.ndarray:
    """[ego y - home-lane y, passing-lane y - home-lane y, ego course] of a candidate family (III-A geometry).

    Read from the control points: the lane-keeping candidate (index 0) starts at the ego and ends
    on the home-lane centre; the pass legs of the overtaking candidates are centred on the
    passing lane (symmetric offsets); the first control-point step gives the course.
    """
    if not isinstance(family, CandidateSet) or len(family) < 2 or family.kind[0] == OVERTAKE:
        raise ValueError("family must be a candidate_family (lane keeping at index 0, then overtaking candidates)")
    cp = family.control_points
    home_y = cp[0, -1, -1, 1]
    pass_y = float(np.mean(cp[1:, 1, 0, 1]))
    step = cp[0, 0, 1] - cp[0, 0, 0]
    return np.array([cp[0, 0, 0, 1] - home_y, pass_y - home_y, math.atan2(step[1], step[0])])


def lane_features(
    paper_features: np.ndarray, context: np.ndarray, max_distance: float = 150.0, lane_width: float = 4.0
) -> np.ndarray:
    """Lane-sorted situation (k, 14) from the paper's vector (k, 4n+1) and the family context (k, 3) (III-B).

    Columns: V_0, the three context values, then for (home lane, ahead), (home lane, behind),
    (passing lane, ahead), (passing lane, behind), (passing lane, second ahead): x_i and
    V_i - V_0. A vehicle's lane relative to the home lane is ``round((y_i + ego offset) / w)``.
    Empty paper slots (x = d = max_distance, y = V = 0) are ignored; a missing vehicle reads as
    ``x = +-max_distance`` at the ego's speed (it cannot matter).
    """
    x_all = np.atleast_2d(np.asarray(paper_features, dtype=float))
    ctx = np.atleast_2d(np.asarray(context, dtype=float))
    n = (x_all.shape[1] - 1) // 4
    if x_all.shape[1] != 4 * n + 1 or n < 1 or ctx.shape != (x_all.shape[0], N_CONTEXT):
        raise ValueError(f"need paper features (k, 4n+1) and context (k, {N_CONTEXT}), got {x_all.shape}, {ctx.shape}")
    x, y = x_all[:, 0 : 2 * n : 2], x_all[:, 1 : 2 * n : 2]
    v0, v = x_all[:, 3 * n], x_all[:, 3 * n + 1 :]
    present = ~((x >= max_distance - 1e-9) & (y == 0.0) & (v == 0.0))
    lane = np.round((y + ctx[:, :1]) / lane_width)
    home = present & (lane == 0)
    passing = present & (lane == np.round(ctx[:, 1:2] / lane_width))  # the passing lane, also two lanes over
    ahead = x > 0.0
    # The five (lane, direction, rank) groups at once, (k, 5, n) distances (inf = not in the group);
    # the fifth group's nearest is the passing lane's second vehicle ahead.
    groups = np.stack([home & ahead, home & ~ahead, passing & ahead, passing & ~ahead, passing & ahead], axis=1)
    dist = np.where(groups, np.abs(x)[:, None, :], np.inf)
    k = np.arange(len(x))
    first_ahead = np.argmin(dist[:, 2], axis=1)
    dist[k, 4, first_ahead] = np.inf
    idx = np.argmin(dist, axis=2)  # (k, 5)
    has = np.isfinite(dist[k[:, None], np.arange(5)[None, :], idx])
    missing_x = max_distance * np.array([1.0, -1.0, 1.0, -1.0, 1.0])
    gap = np.where(has, x[k[:, None], idx], missing_x)
    speed = np.where(has, v[k[:, None], idx] - v0[:, None], 0.0)
    pairs = np.stack([gap, speed], axis=2).reshape(len(x), -1)
    return np.concatenate([v0[:, None], ctx, pairs], axis=1)


def feature_count(feature_set: str, n: int) -> int:
    """Classifier input size F of ``feature_set`` for n observed vehicles."""
    sizes = {
        "paper": 4 * n + 1,
        "paper+lane": 4 * n + 1 + N_CONTEXT,
        "lanes": N_LANE_FEATURES,
        "lanes+a0": N_LANE_FEATURES + 1,
    }
    if feature_set not in sizes:
        raise ValueError(f"feature_set must be one of {FEATURE_SETS}, got {feature_set!r}")
    return sizes[feature_set]


def selector_features(
    paper_features: np.ndarray,
    context: np.ndarray | None,
    feature_set: str,
    max_distance: float = 150.0,
    acceleration: np.ndarray | float | None = None,
) -> np.ndarray:
    """The classifier input (k, F) for ``feature_set`` from paper features (k, 4n+1), family context
    (k, 3) and, for ``lanes+a0``, the ego's last commanded acceleration (k,) [m/s^2]."""
    if feature_set not in FEATURE_SETS:
        raise ValueError(f"feature_set must be one of {FEATURE_SETS}, got {feature_set!r}")
    x = np.atleast_2d(np.asarray(paper_features, dtype=float))
    if feature_set == "paper":
        return x
    if context is None:
        raise ValueError(f"feature_set {feature_set!r} needs the family context (family_context)")
    ctx = np.atleast_2d(np.asarray(context, dtype=float))
    if ctx.shape != (x.shape[0], N_CONTEXT):
        raise ValueError(f"context must have shape ({x.shape[0]}, {N_CONTEXT}), got {ctx.shape}")
    if feature_set == "lanes":
        return lane_features(x, ctx, max_distance)
    if feature_set == "lanes+a0":
        if acceleration is None:
            raise ValueError("feature_set 'lanes+a0' needs the ego acceleration")
        a0 = np.broadcast_to(np.asarray(acceleration, dtype=float).reshape(-1, 1), (x.shape[0], 1))
        return np.concatenate([lane_features(x, ctx, max_distance), a0], axis=1)
    return np.concatenate([x, ctx], axis=1)


# --------------------------------------------------------------------------------------------
# The classifier: libsvm's one-vs-one RBF decision in numpy
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class RbfSvm:
    """StandardScaler + multi-class RBF SVC (one-vs-one, libsvm layout) as plain arrays."""

    mean: np.ndarray  # (F,) scaler mean
    scale: np.ndarray  # (F,) scaler scale
    support_vectors: np.ndarray  # (S, F) in scaled units
    dual_coef: np.ndarray  # (L-1, S)
    intercept: np.ndarray  # (L (L-1) / 2,)
    n_support: np.ndarray  # (L,) support vectors per class, in class order
    classes: np.ndarray  # (L,) labels of the classes seen in training
    gamma: float

    def __post_init__(self) -> None:
        for name in ("mean", "scale", "support_vectors", "dual_coef", "intercept", "n_support", "classes"):
            object.__setattr__(self, name, np.asarray(getattr(self, name)))
        n_cls = len(self.classes)
        s, f = self.support_vectors.shape
        if (
            self.mean.shape != (f,)
            or self.scale.shape != (f,)
            or self.dual_coef.shape != (n_cls - 1, s)
            or self.intercept.shape != (n_cls * (n_cls - 1) // 2,)
            or self.n_support.shape != (n_cls,)
            or int(self.n_support.sum()) != s
            or n_cls < 2
        ):
            raise ValueError("RbfSvm arrays have inconsistent shapes (not a fitted multi-class SVC)")
        if not (math.isfinite(self.gamma) and self.gamma > 0):
            raise ValueError(f"RbfSvm.gamma must be finite and > 0, got {self.gamma}")
        # One-vs-one pair tables in libsvm order (i < j): pair (i, j) sums dual_coef[j-1] over
        # class i's vectors and dual_coef[i] over class j's, so every pair is one row of a weight
        # matrix applied to a single kernel row. Built once per model (loop over class pairs).
        start = np.concatenate([[0], np.cumsum(self.n_support)])
        pi, pj = np.triu_indices(n_cls, k=1)
        weight = np.zeros((len(pi), s))
        for p, (i, j) in enumerate(zip(pi, pj, strict=True)):
            weight[p, start[i] : start[i + 1]] = self.dual_coef[j - 1, start[i] : start[i + 1]]
            weight[p, start[j] : start[j + 1]] = self.dual_coef[i, start[j] : start[j + 1]]
        eye = np.eye(n_cls)
        object.__setattr__(self, "_first", eye[pi])  # (pairs, L) one-hot of the pair's first class
        object.__setattr__(self, "_second", eye[pj])
        object.__setattr__(self, "_weight", weight)
        object.__setattr__(self, "_sv_sq", np.sum(self.support_vectors**2, axis=1))

    @property
    def n_features(self) -> int:
        """Input dimension F."""
        return self.mean.shape[0]

    @classmethod
    def from_sklearn(cls, pipeline: Any) -> RbfSvm:
        """Export a fitted ``Pipeline(StandardScaler(), SVC(kernel="rbf"))``."""
        scaler, svc = pipeline[0], pipeline[-1]
        if getattr(svc, "kernel", None) != "rbf" or len(pipeline) != 2:
            raise ValueError("expected Pipeline(StandardScaler(), SVC(kernel='rbf'))")
        return cls(
            mean=scaler.mean_,
            scale=scaler.scale_,
            support_vectors=svc.support_vectors_,
            dual_coef=svc.dual_coef_,
            intercept=svc.intercept_,
            n_support=svc.n_support_,
            classes=svc.classes_,
            gamma=float(svc._gamma),
        )

    def to_arrays(self) -> dict[str, Any]:
        """The stored form: a dict of plain arrays (saved as ``.npz``, :func:`save_model_arrays`)."""
        return {
            "format": MODEL_FORMAT,
            "mean": self.mean,
            "scale": self.scale,
            "support_vectors": self.support_vectors,
            "dual_coef": self.dual_coef,
            "intercept": self.intercept,
            "n_support": self.n_support,
            "classes": self.classes,
            "gamma": self.gamma,
        }

    @classmethod
    def from_arrays(cls, arrays: dict[str, Any]) -> RbfSvm:
        """Inverse of :meth:`to_arrays`; ``ValueError`` on another format."""
        if not isinstance(arrays, dict) or str(arrays.get("format")) != MODEL_FORMAT:
            raise ValueError(f"not a selector model of format {MODEL_FORMAT!r}")
        expected = {"mean", "scale", "support_vectors", "dual_coef", "intercept", "n_support", "classes", "gamma"}
        if set(arrays) - {"format"} != expected:
            raise ValueError(
                f"selector model arrays must be {sorted(expected)}, got {sorted(set(arrays) - {'format'})}"
            )
        return cls(**{k: v for k, v in arrays.items() if k not in ("format", "gamma")}, gamma=float(arrays["gamma"]))

    def pairwise_decision(self, x: np.ndarray) -> np.ndarray:
        """One-vs-one decision values (k, L(L-1)/2); > 0 votes for the first class of the pair (libsvm)."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        if x.shape[1] != self.n_features:
            raise ValueError(f"features must have {self.n_features} columns, got {x.shape[1]}")
        z = (x - self.mean) / self.scale
        sq = np.maximum(np.sum(z**2, axis=1)[:, None] + self._sv_sq[None, :] - 2.0 * z @ self.support_vectors.T, 0.0)
        kernel = np.exp(-self.gamma * sq)
        return kernel @ self._weight.T + self.intercept

    def _scores(self, dec: np.ndarray) -> np.ndarray:
        second_wins = (dec < 0).astype(float)
        votes = (1.0 - second_wins) @ self._first + second_wins @ self._second
        conf = dec @ self._first - dec @ self._second
        return votes + conf / (3.0 * (np.abs(conf) + 1.0))

    def _predict(self, dec: np.ndarray) -> np.ndarray:
        first_wins = (dec > 0).astype(float)
        votes = first_wins @ self._first + (1.0 - first_wins) @ self._second
        return np.argmax(votes, axis=1)

    def scores(self, x: np.ndarray) -> np.ndarray:
        """Per-class score (k, L): one-vs-one votes plus confidences squashed to (-1/3, 1/3)
        (sklearn's ``decision_function_shape="ovr"``), used to rank classes."""
        return self._scores(self.pairwise_decision(x))

    def predict(self, x: np.ndarray) -> np.ndarray:
        """libsvm's prediction (k,): most one-vs-one votes, ties to the lowest class."""
        return self.classes[self._predict(self.pairwise_decision(x))]

    def ranking(self, x: np.ndarray) -> np.ndarray:
        """Class labels (k, L) ordered best first (the predicted label first, then by score)."""
        dec = self.pairwise_decision(x)
        score = self._scores(dec)
        score[np.arange(len(score)), self._predict(dec)] = np.inf
        return self.classes[np.argsort(-score, axis=1, kind="stable")]


# --------------------------------------------------------------------------------------------
# Model files: plain arrays, never pickle
# --------------------------------------------------------------------------------------------


def metadata_path(model_path: str | Path) -> Path:
    """The metadata file beside a model: ``<name>.json``."""
    return Path(model_path).with_suffix(".json")


def save_model_arrays(path: str | Path, arrays: dict[str, Any]) -> None:
    """Write :meth:`RbfSvm.to_arrays` as a compressed ``.npz`` of plain (non-object) arrays."""
    np.savez_compressed(Path(path), **{k: np.asarray(v) for k, v in arrays.items()})


def load_model_arrays(path: str | Path) -> dict[str, Any]:
    """The arrays of a ``.npz`` model file, read with ``allow_pickle=False``: a pickle (e.g. an old
    joblib model) or an object array raises ``ValueError`` instead of executing code."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (ValueError, OSError, zipfile.BadZipFile, EOFError, AttributeError) as exc:
        raise ValueError(
            f"selector model {path} is not a plain-array .npz file ({type(exc).__name__}: {exc}); "
            "pickled models (joblib, .pkl) are refused because loading them can execute code"
        ) from exc


# --------------------------------------------------------------------------------------------
# The selector (III-B/C): a stateless prediction of the search tiers
# --------------------------------------------------------------------------------------------


class SvmPrimitiveSelector:
    """The learned selector (III-B/C): ``tiers(paper features, family, acceleration)`` -> the
    predicted label and the family indices of each widening tier: the predicted class, with its
    neighbouring classes, all N (:meth:`ClassLayout.tiers`; a predicted ``none`` starts from the
    best-ranked overtaking class). Stateless: the same input gives the same tiers (predictions
    are memoised by input). The planner's search widens (:func:`planners.search.evaluate_situation`).
    """

    def __init__(
        self, model: RbfSvm, layout: ClassLayout, feature_set: str = "paper", metadata: dict[str, Any] | None = None
    ) -> None:
        if not isinstance(model, RbfSvm):
            raise TypeError(f"model must be an RbfSvm, got {type(model).__name__}")
        if not isinstance(layout, ClassLayout):
            raise TypeError(f"layout must be a ClassLayout, got {type(layout).__name__}")
        if feature_set not in FEATURE_SETS:
            raise ValueError(f"feature_set must be one of {FEATURE_SETS}, got {feature_set!r}")
        if np.any(model.classes < 0) or np.any(model.classes > layout.none_label):
            raise ValueError(
                f"model classes {model.classes.tolist()} are outside the layout's labels 0..{layout.none_label}"
            )
        if not np.any(model.classes < layout.none_label):
            raise ValueError("model never predicts an overtaking class")
        self.model = model
        self.layout = layout
        self.feature_set = feature_set
        self.metadata = dict(metadata or {})
        self._class_tiers = [layout.tiers(k) for k in range(layout.c)]
        self._memo: dict[bytes, tuple[int, list[np.ndarray]]] = {}  # input bytes -> (label, tiers)

    # -- persistence ---------------------------------------------------------------------
    @classmethod
    def load(
        cls,
        path: str | Path | None = None,
        *,
        primitives: PrimitiveConfig | None = None,
        observed_vehicles: int | None = None,
        max_distance: float | None = None,
    ) -> SvmPrimitiveSelector:
        """Load a ``.npz`` model + metadata; ``ValueError`` if the file is not plain arrays (a pickle is
        refused) or they do not match the given planner settings."""
        path = Path(DEFAULT_MODEL_PATH if path is None else path)
        meta_file = metadata_path(path)
        if not path.is_file() or not meta_file.is_file():
            raise FileNotFoundError(
                f"selector model {path} or its metadata {meta_file} is missing "
                "(train one with `./run.sh bench-cli svm-train`)"
            )
        arrays = load_model_arrays(path)
        meta = json.loads(meta_file.read_text())
        layout = ClassLayout(P=int(meta["P"]), Q=int(meta["Q"]), m=int(meta["m"]))
        if int(meta["c"]) != layout.c or int(meta["N"]) != layout.n_overtaking:
            raise ValueError(
                f"selector metadata is inconsistent: N={meta['N']}, c={meta['c']} "
                f"for P={layout.P}, Q={layout.Q}, m={layout.m}"
            )
        mismatches = []
        if primitives is not None:
            want = {
                "P": primitives.P,
                "Q": primitives.Q,
                "lateral_span": float(primitives.lateral_span),
                "lane_change_length_range": [float(v) for v in primitives.lane_change_length_range],
            }
            have = {
                "P": layout.P,
                "Q": layout.Q,
                "lateral_span": float(meta["lateral_span"]),
                "lane_change_length_range": [float(v) for v in meta["lane_change_length_range"]],
            }
            mismatches += [f"{k}: model {have[k]} != planner {want[k]}" for k in want if have[k] != want[k]]
        if observed_vehicles is not None and int(meta["n"]) != int(observed_vehicles):
            mismatches.append(f"observed vehicles n: model {meta['n']} != planner {observed_vehicles}")
        if max_distance is not None and float(meta["max_distance"]) != float(max_distance):
            mismatches.append(f"observation max_distance: model {meta['max_distance']} != planner {max_distance}")
        if mismatches:
            raise ValueError(f"selector model {path.name} does not match the planner: " + "; ".join(mismatches))
        model = RbfSvm.from_arrays(arrays)
        n_features = feature_count(meta["feature_set"], int(meta["n"]))
        if model.n_features != n_features:
            raise ValueError(f"selector model has {model.n_features} inputs, metadata says {n_features}")
        return cls(model, layout, meta["feature_set"], meta)

    def save(self, path: str | Path, metadata: dict[str, Any]) -> None:
        """Write the model (``.npz`` of plain arrays) and ``metadata`` (+ the layout) as JSON beside it."""
        path = Path(path)
        if path.suffix != ".npz":
            raise ValueError(f"a selector model is saved as .npz, got {path.name}")
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = {**metadata, **self.layout.to_dict(), "feature_set": self.feature_set, "format": MODEL_FORMAT}
        save_model_arrays(path, self.model.to_arrays())
        metadata_path(path).write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n")
        self.metadata = meta

    # -- prediction ----------------------------------------------------------------------
    def features(
        self, paper_features: np.ndarray, family: CandidateSet | None, acceleration: float = 0.0
    ) -> np.ndarray:
        """The classifier input (1, F) for one call (``acceleration``: the ego's last commanded one, ``lanes+a0``)."""
        context = family_context(family) if self.feature_set != "paper" else None
        return selector_features(
            paper_features,
            None if context is None else context[None],
            self.feature_set,
            float(self.metadata.get("max_distance", 150.0)),
            float(acceleration),
        )

    def tiers_for(self, ranking: np.ndarray) -> list[np.ndarray]:
        """Widening tiers (family indices) for a best-first class ranking (III-C)."""
        best = int(ranking[0])
        if best == self.layout.none_label:
            runner_up = int(ranking[1]) if len(ranking) > 1 else 0
            return self._class_tiers[runner_up]
        return self._class_tiers[best]

    def classify(self, x: np.ndarray) -> tuple[int, list[np.ndarray]]:
        """(predicted label, widening tiers) for the classifier input x (1, F)."""
        key = np.asarray(x, dtype=float).tobytes()
        hit = self._memo.get(key)
        if hit is None:
            if len(self._memo) >= 64:
                self._memo.clear()
            ranking = self.model.ranking(x)[0]
            hit = self._memo[key] = (int(ranking[0]), self.tiers_for(ranking))
        return hit

    def tiers(
        self, paper_features: np.ndarray, family: CandidateSet, acceleration: float = 0.0
    ) -> tuple[int, list[np.ndarray]]:
        """(label, family indices of each widening tier) for one situation (III-B/C); lane keeping
        (index 0) is added by the planner."""
        return self.classify(self.features(paper_features, family, acceleration))


def search_tiers(
    selector: Any, paper_features: np.ndarray, family: CandidateSet, acceleration: float = 0.0
) -> tuple[int | None, list[np.ndarray] | None]:
    """The search tiers of any selector: an :class:`SvmPrimitiveSelector`'s (label, tiers), or for a
    plain callable ``(features, family) -> indices | None`` one tier and no label (None: search all)."""
    if isinstance(selector, SvmPrimitiveSelector):
        return selector.tiers(paper_features, family, acceleration)
    chosen = selector(paper_features, family)
    return None, (None if chosen is None else [np.asarray(chosen)])


def load_selector(
    selector: Any,
    model_path: str | Path | None,
    primitives: PrimitiveConfig,
    observed_vehicles: int,
    max_distance: float,
) -> Any:
    """The planner's selector from its ``selector`` argument: ``"svm"`` loads the (shipped) model
    checked against the planner, an :class:`SvmPrimitiveSelector` is checked, a callable is kept,
    None searches every candidate."""
    if isinstance(selector, str):
        if selector != "svm":
            raise ValueError(f"selector must be 'svm', an SvmPrimitiveSelector, a callable or None, got {selector!r}")
        try:
            return SvmPrimitiveSelector.load(
                model_path, primitives=primitives, observed_vehicles=observed_vehicles, max_distance=max_distance
            )
        except ValueError as exc:
            raise ValueError(f"{exc} (selector=None searches all N candidates)") from exc
    if model_path is not None:
        raise ValueError("model_path is only used with selector='svm'")
    if selector is not None and not callable(selector) and not isinstance(selector, SvmPrimitiveSelector):
        raise TypeError(f"selector must be callable (features, family) -> indices, got {type(selector).__name__}")
    if isinstance(selector, SvmPrimitiveSelector) and (selector.layout.P, selector.layout.Q) != (
        primitives.P,
        primitives.Q,
    ):
        raise ValueError(
            f"selector layout P x Q = {selector.layout.P} x {selector.layout.Q} does not match the "
            f"planner's {primitives.P} x {primitives.Q} (selector=None searches all)"
        )
    return selector
