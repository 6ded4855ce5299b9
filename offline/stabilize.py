"""Rigid stabilisation (SPEC step 1): remove head motion with a per-frame Kabsch fit."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RigidMotion:
    """Per-frame rigid transforms that take each frame onto the reference pose.

    ``x_stable = rotation[t] @ (x - centroid[t]) + target_centroid`` and back with the transpose.

    Attributes
    ----------
    rotation : (T, 3, 3) float64
    centroid : (T, 3) float64
        Centroid of the reference points in each frame.
    target_centroid : (3,) float64
        Centroid of the reference points in the reference pose.
    """

    rotation: np.ndarray
    centroid: np.ndarray
    target_centroid: np.ndarray


def kabsch(moving: np.ndarray, target: np.ndarray) -> RigidMotion:
    """Best rotations and translations, no scale, of ``moving[t]`` onto ``target`` (batched Kabsch).

    Parameters
    ----------
    moving : (T, K, 3) float
        The reference points in every frame.
    target : (K, 3) float
        The reference points in the reference pose.
    """
    centroid = moving.mean(axis=1)
    target_centroid = target.mean(axis=0)
    p = moving - centroid[:, None, :]
    q = target - target_centroid
    h = np.einsum("tki,kj->tij", p, q)
    u, _, vt = np.linalg.svd(h)
    # Reflection guard: det(R) must be +1.
    d = np.sign(np.linalg.det(np.einsum("tji,tkj->tik", vt, u)))
    d[d == 0] = 1.0
    fix = np.ones((moving.shape[0], 3))
    fix[:, 2] = d
    rotation = np.einsum("tji,tj,tkj->tik", vt, fix, u)
    return RigidMotion(rotation, centroid, target_centroid)


def check_references(reference_pose: np.ndarray, what: str) -> None:
    """Kabsch needs at least 3 reference points that are not on one line."""
    if reference_pose.shape[0] < 3:
        raise ValueError(f"stabilisation needs at least 3 reference points, got {reference_pose.shape[0]} ({what})")
    centred = reference_pose - reference_pose.mean(axis=0)
    s = np.linalg.svd(centred, compute_uv=False)
    if s[1] <= 1e-9 * max(s[0], 1e-300):
        raise ValueError(f"stabilisation reference points are collinear ({what})")


# Frames transformed at once: bounds the temporaries to a slice of the take.
_CHUNK_VALUES = 1 << 22


def stabilise(positions: np.ndarray, motion: RigidMotion, out: np.ndarray | None = None) -> np.ndarray:
    """``(T, N, 3)`` positions in the reference frame (into ``out``, which may be ``positions``)."""
    out = np.empty(positions.shape) if out is None else out
    step = max(1, _CHUNK_VALUES // max(1, 3 * positions.shape[1]))
    for lo in range(0, positions.shape[0], step):
        sl = slice(lo, lo + step)
        part = positions[sl] - motion.centroid[sl, None, :]
        out[sl] = np.einsum("tij,tnj->tni", motion.rotation[sl], part) + motion.target_centroid
    return out


def unstabilise(positions: np.ndarray, motion: RigidMotion, out: np.ndarray | None = None) -> np.ndarray:
    """Map stabilised ``(T, N, 3)`` positions back with each frame's inverse transform (into ``out``)."""
    out = np.empty(positions.shape) if out is None else out
    step = max(1, _CHUNK_VALUES // max(1, 3 * positions.shape[1]))
    for lo in range(0, positions.shape[0], step):
        sl = slice(lo, lo + step)
        part = positions[sl] - motion.target_centroid
        out[sl] = np.einsum("tji,tnj->tni", motion.rotation[sl], part) + motion.centroid[sl, None, :]
    return out


RIGID_COUNT = 4  # reference points a suggestion names
RIGID_SPREAD = 0.25  # of the face's size: the least distance between two suggested points
HEAD_MOTION = 0.01  # of the face's size: the mean displacement of the head's motion worth a warning


def rigid_points(x: np.ndarray, analysed: np.ndarray, frames: int = 40, most: int = 200) -> np.ndarray:
    """The analysed points of ``x`` (T, N, 3) that move most as one rigid body (the skull's: forehead, nose
    bridge): `RIGID_COUNT` points, at least `RIGID_SPREAD` of the face's size apart, whose distances to each
    other vary least over the take (their standard deviation over the mean, over at most ``frames`` frames of it
    and ``most`` points of it, evenly spaced). The pair that varies least first, then, one at a time, the point
    whose largest variation to those chosen is least. Empty when fewer than 3 points qualify."""
    t_idx = np.unique(np.linspace(0, x.shape[0] - 1, min(frames, x.shape[0])).round().astype(np.int64))
    sample = x[t_idx]
    cand = np.flatnonzero(analysed & np.isfinite(sample).all(axis=(0, 2)))
    if cand.size > most:
        cand = cand[np.unique(np.linspace(0, cand.size - 1, most).round().astype(np.int64))]
    if cand.size < 3:
        return np.empty(0, dtype=np.int64)
    p = sample[:, cand]
    d = np.linalg.norm(p[:, :, None, :] - p[:, None, :, :], axis=3)  # (F, M, M)
    mean = d.mean(axis=0)
    size = float(np.ptp(p.reshape(-1, 3), axis=0).max())
    with np.errstate(invalid="ignore", divide="ignore"):
        vary = d.std(axis=0) / mean
    far = mean >= RIGID_SPREAD * size
    vary = np.where(far & np.isfinite(vary), vary, np.inf)
    np.fill_diagonal(vary, np.inf)
    a, b = np.unravel_index(int(np.argmin(vary)), vary.shape)
    if not np.isfinite(vary[a, b]):
        return np.empty(0, dtype=np.int64)
    chosen = [int(a), int(b)]
    while len(chosen) < RIGID_COUNT:
        worst = vary[:, chosen].max(axis=1)
        worst[chosen] = np.inf
        best = int(np.argmin(worst))
        if not np.isfinite(worst[best]):
            break
        chosen.append(best)
    return cand[np.array(chosen)] if len(chosen) >= 3 else np.empty(0, dtype=np.int64)


def head_motion(x: np.ndarray, index: np.ndarray, frames: int = 200, most: int = 200) -> float:
    """How far the rigid motion of the points ``index`` moves the face, on average over frames and points, as a
    share of the face's size (its median frame's largest extent): what stabilising on them would remove. Read on
    at most ``frames`` frames and ``most`` points of ``x`` (T, N, 3), evenly spaced."""
    t_idx = np.unique(np.linspace(0, x.shape[0] - 1, min(frames, x.shape[0])).round().astype(np.int64))
    xs = x[t_idx]
    ok = np.isfinite(xs[:, index]).all(axis=(1, 2))
    pts = np.flatnonzero(np.isfinite(xs[ok]).all(axis=(0, 2)))
    if ok.sum() < 2 or pts.size == 0:
        return 0.0
    pts = pts[np.unique(np.linspace(0, pts.size - 1, min(most, pts.size)).round().astype(np.int64))]
    xs = xs[ok]
    reference = np.median(xs[:, index], axis=0)
    motion = kabsch(xs[:, index], reference)
    face = xs[:, pts]
    still = stabilise(face, motion)
    size = float(np.ptp(np.median(face, axis=0), axis=0).max()) or 1.0
    return float(np.linalg.norm(still - face, axis=2).mean()) / size
