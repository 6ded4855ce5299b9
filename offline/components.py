"""Components by breadth-first grouping of similar principal directions (paper 4.2, SPEC step 5)."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree


@dataclass(frozen=True)
class Components:
    """A partition of the moving points into components.

    Attributes
    ----------
    axis : (N, 3) float64
        Signed axes: each member's ``u_n`` flipped the way of the axis it joined by; other points as given.
    label : (N,) int64
        Component id of each point, -1 for static points (and points left out of the analysis).
    members : list of (n_c,) int64
        Point indices of each component, ascending.
    strength : (C,) float64
        The seed's ``m_n``.
    seeds : (C,) int64
    """

    axis: np.ndarray
    label: np.ndarray
    members: list[np.ndarray]
    strength: np.ndarray
    seeds: np.ndarray

    @property
    def count(self) -> int:
        return len(self.members)


def signed_seed_axis(u: np.ndarray) -> np.ndarray:
    """The axis signed so that its largest-magnitude coordinate is positive (ties: lower coordinate)."""
    k = int(np.argmax(np.abs(u)))
    return -u if u[k] < 0 else u.copy()


def axis_angles(axes: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Angles between axes and a reference axis, ``arccos(min(1, |u_a . u_b|))`` in radians."""
    return np.arccos(np.minimum(1.0, np.abs(axes @ ref)))


def neighbours(
    connectivity: str, x0: np.ndarray, faces: np.ndarray | None = None, k: int = 8
) -> list[np.ndarray] | None:
    """Neighbour lists (ascending indices) for "mesh" or "knn"; None for "any"."""
    points = x0.shape[0]
    if connectivity == "any":
        return None
    if connectivity == "mesh":
        if faces is None or len(faces) == 0:
            raise ValueError("connectivity 'mesh' needs mesh faces, and the take has none")
        edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
        edges = np.concatenate([edges, edges[:, ::-1]])
        edges = np.unique(edges, axis=0)
        starts = np.searchsorted(edges[:, 0], np.arange(points + 1))
        return [edges[starts[n] : starts[n + 1], 1] for n in range(points)]
    if connectivity == "knn":
        k = min(k, points - 1)
        if k < 1:
            return [np.empty(0, dtype=np.int64) for _ in range(points)]
        _, idx = cKDTree(x0).query(x0, k=k + 1)
        return [np.sort(row[row != n][:k]) for n, row in enumerate(idx)]
    raise ValueError(f"connectivity must be 'any', 'mesh' or 'knn', got {connectivity!r}")


def find_components(
    axis: np.ndarray,
    magnitude: np.ndarray,
    moving: np.ndarray,
    theta_deg: float = 20.0,
    linkage: str = "seed",
    adjacency: list[np.ndarray] | None = None,
) -> Components:
    """Group moving points whose principal directions lie within ``theta`` (SPEC step 5).

    Parameters
    ----------
    axis : (N, 3) float
        Unit principal directions ``u_n``.
    magnitude : (N,) float
        ``m_n``; seeds are taken in decreasing ``m_n`` (ties: lower index).
    moving : (N,) bool
        Points that may join a component.
    theta_deg : float
        Largest angle between axes, in degrees.
    linkage : "seed" | "chain"
        Compare with the seed's axis, or with the axis of the point a candidate was reached from.
    adjacency : list of neighbour arrays, or None for "any two points"
    """
    if linkage not in ("seed", "chain"):
        raise ValueError(f"linkage must be 'seed' or 'chain', got {linkage!r}")
    theta = np.deg2rad(theta_deg)
    points = axis.shape[0]
    signed = np.array(axis, dtype=np.float64, copy=True)
    label = np.full(points, -1, dtype=np.int64)
    free = np.asarray(moving, dtype=bool).copy()
    members: list[np.ndarray] = []
    seeds: list[int] = []
    order = np.lexsort((np.arange(points), -magnitude))
    for seed in order:
        if not free[seed]:
            continue
        c = len(members)
        seeds.append(int(seed))
        signed[seed] = signed_seed_axis(signed[seed])
        free[seed] = False
        label[seed] = c
        if adjacency is None and linkage == "seed":
            # Every free moving point within theta of the seed joins at once.
            cand = np.flatnonzero(free)
            join = cand[axis_angles(signed[cand], signed[seed]) <= theta]
            _join(signed, join, signed[seed])
            free[join] = False
            label[join] = c
        else:
            queue = deque([int(seed)])
            while queue:
                p = queue.popleft()
                ref = signed[p] if linkage == "chain" else signed[seed]
                cand = np.flatnonzero(free) if adjacency is None else adjacency[p][free[adjacency[p]]]
                join = cand[axis_angles(signed[cand], ref) <= theta]
                _join(signed, join, ref)
                free[join] = False
                label[join] = c
                queue.extend(int(j) for j in join)
        members.append(np.flatnonzero(label == c))
    strength = magnitude[np.asarray(seeds, dtype=np.int64)] if seeds else np.empty(0)
    return Components(signed, label, members, np.asarray(strength, dtype=np.float64), np.asarray(seeds, dtype=np.int64))


def _join(signed: np.ndarray, join: np.ndarray, ref: np.ndarray) -> None:
    """Flip joined axes to point the way of the axis they were compared with."""
    flip = join[signed[join] @ ref < 0]
    signed[flip] *= -1.0
