"""The paper's feature vector (section III-B) as the default observation layout.

This module is the contract between the environment and every policy: the env writes
observations with :meth:`FeatureLayout.encode`, policies read them with
:meth:`FeatureLayout.decode`. It is pure numpy and knows nothing about highway-env.

Frame and signs (SI units): road frame, ``x`` along the driving direction of the ego lane,
``y`` across the road, ``y = 0`` at the centre of lane 0 and increasing with the lane index
(highway-env's convention: lane 0 is the left-most lane, so +y points to the ego's right).
Heading is measured from +x towards +y.

Layout for ``n`` observed traffic vehicles (slots sorted by true distance, nearest first)::

    [0, 2n)        x_1, y_1, ..., x_n, y_n   relative position of traffic vehicle i (i - ego) [m]
    [2n, 3n)       d_1 .. d_n                Euclidean distance to vehicle i [m]
    [3n]           V_0                       ego speed [m/s]
    [3n+1, 4n+1)   V_1 .. V_n                longitudinal velocity of vehicle i, signed [m/s]
    [4n+1, 5n+1)   p_1 .. p_n                presence flag (1 = slot holds a vehicle)
    [5n+1]         y_ego                     ego lateral position on the road [m]
    [5n+2]         psi_ego                   ego heading relative to the road [rad]

The first ``4n + 1`` values are exactly the paper's vector
``{(x_1, y_1) .. (x_n, y_n), d_1 .. d_n, V_0, V_1 .. V_n}``. An empty slot is padded as a
vehicle that cannot matter: ``x = d = max_distance``, ``y = 0``, ``V = 0``, presence ``0``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MAX_SPEED = 40.0
"""Bound on any reported speed [m/s] (highway-env's ``Vehicle.MAX_SPEED``)."""


@dataclass(frozen=True)
class DecodedObservation:
    """A feature vector split into named arrays (see module docstring for units)."""

    rel_position: np.ndarray  # (n, 2) [m]
    distance: np.ndarray  # (n,) [m]
    ego_speed: float  # [m/s]
    velocity: np.ndarray  # (n,) [m/s], along +x
    present: np.ndarray  # (n,) bool
    ego_lateral: float  # [m]
    ego_heading: float  # [rad]


@dataclass(frozen=True)
class FeatureLayout:
    """Index map and bounds of the feature-vector observation for ``n`` vehicle slots."""

    n: int = 6
    max_distance: float = 150.0
    max_lateral: float = 16.0

    def __post_init__(self) -> None:
        if not isinstance(self.n, (int, np.integer)) or isinstance(self.n, bool) or self.n < 1:
            raise ValueError(f"observed_vehicles must be an integer >= 1, got {self.n!r}")
        if not (self.max_distance > 0 and np.isfinite(self.max_distance)):
            raise ValueError(f"max_distance must be finite and > 0, got {self.max_distance!r}")

    @property
    def size(self) -> int:
        """Length of the observation vector (5n + 3)."""
        return 5 * self.n + 3

    @property
    def paper_size(self) -> int:
        """Length of the paper's feature vector (4n + 1), a prefix of the observation."""
        return 4 * self.n + 1

    @property
    def speed_index(self) -> int:
        return 3 * self.n

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Finite lower and upper bounds of every entry, in layout order."""
        n = self.n
        low = np.empty(self.size, dtype=np.float32)
        high = np.empty(self.size, dtype=np.float32)
        low[0 : 2 * n : 2], high[0 : 2 * n : 2] = -self.max_distance, self.max_distance
        low[1 : 2 * n : 2], high[1 : 2 * n : 2] = -self.max_lateral, self.max_lateral
        low[2 * n : 3 * n] = 0.0
        high[2 * n : 3 * n] = np.hypot(self.max_distance, self.max_lateral)
        low[3 * n], high[3 * n] = 0.0, MAX_SPEED
        low[3 * n + 1 : 4 * n + 1], high[3 * n + 1 : 4 * n + 1] = -MAX_SPEED, MAX_SPEED
        low[4 * n + 1 : 5 * n + 1], high[4 * n + 1 : 5 * n + 1] = 0.0, 1.0
        low[5 * n + 1], high[5 * n + 1] = -self.max_lateral, self.max_lateral
        low[5 * n + 2], high[5 * n + 2] = -np.pi, np.pi
        return low, high

    def encode(
        self,
        rel_position: np.ndarray,
        velocity: np.ndarray,
        ego_speed: float,
        ego_lateral: float,
        ego_heading: float,
    ) -> np.ndarray:
        """Pack up to ``n`` vehicles (already sorted, nearest first) into a clipped float32 vector."""
        rel_position = np.asarray(rel_position, dtype=np.float64).reshape(-1, 2)
        velocity = np.asarray(velocity, dtype=np.float64).reshape(-1)
        k = min(len(rel_position), self.n)
        n = self.n
        pos = np.zeros((n, 2))
        pos[:, 0] = self.max_distance
        vel = np.zeros(n)
        present = np.zeros(n)
        pos[:k] = rel_position[:k]
        pos[:, 0] = np.clip(pos[:, 0], -self.max_distance, self.max_distance)
        pos[:, 1] = np.clip(pos[:, 1], -self.max_lateral, self.max_lateral)
        vel[:k] = velocity[:k]
        present[:k] = 1.0
        out = np.empty(self.size, dtype=np.float64)
        out[0 : 2 * n] = pos.reshape(-1)
        out[2 * n : 3 * n] = np.hypot(pos[:, 0], pos[:, 1])
        out[3 * n] = ego_speed
        out[3 * n + 1 : 4 * n + 1] = vel
        out[4 * n + 1 : 5 * n + 1] = present
        out[5 * n + 1] = ego_lateral
        out[5 * n + 2] = ego_heading
        low, high = self.bounds()
        return np.clip(out, low, high).astype(np.float32)

    def decode(self, obs: np.ndarray) -> DecodedObservation:
        """Split an observation vector into named arrays; raises ``ValueError`` on a wrong shape."""
        obs = np.asarray(obs, dtype=np.float64)
        if obs.shape != (self.size,):
            raise ValueError(
                f"observation must have shape ({self.size},) for n={self.n} vehicle slots, got {obs.shape}"
            )
        n = self.n
        return DecodedObservation(
            rel_position=obs[0 : 2 * n].reshape(n, 2),
            distance=obs[2 * n : 3 * n],
            ego_speed=float(obs[3 * n]),
            velocity=obs[3 * n + 1 : 4 * n + 1],
            present=obs[4 * n + 1 : 5 * n + 1] > 0.5,
            ego_lateral=float(obs[5 * n + 1]),
            ego_heading=float(obs[5 * n + 2]),
        )

    def paper_features(self, obs: np.ndarray) -> np.ndarray:
        """The paper's ``4n + 1`` feature vector (section III-B) from an observation (or a batch)."""
        obs = np.asarray(obs)
        return obs[..., : self.paper_size]
