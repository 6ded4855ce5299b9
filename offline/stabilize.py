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
