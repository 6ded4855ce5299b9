"""Neutral pose and per-point principal directions (paper 4.2, SPEC steps 3-4)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Points per batch: bounds the (T, n, 3) displacement temporaries.
_CHUNK_VALUES = 1 << 22

Neutral = int | tuple[int, int] | str


def parse_neutral(text: str) -> Neutral:
    """``"0"`` -> frame 0, ``"10:20"`` -> mean of frames [10, 20), ``"median"`` -> per-point median."""
    text = text.strip()
    if text == "median":
        return "median"
    if ":" in text:
        a, b = text.split(":", 1)
        return (int(a), int(b))
    return int(text)


def neutral_pose(x_f: np.ndarray, neutral: Neutral = 0) -> np.ndarray:
    """The neutral pose ``X0`` (N, 3) of a filtered take ``x_f`` (T, N, 3) (SPEC step 3)."""
    frames = x_f.shape[0]
    if isinstance(neutral, str):
        if neutral != "median":
            raise ValueError(f"neutral must be a frame, a range a:b or 'median', got {neutral!r}")
        return np.median(x_f, axis=0)
    if isinstance(neutral, tuple):
        a, b = neutral
        if not 0 <= a < b <= frames:
            raise ValueError(f"neutral range [{a}, {b}) is not inside the take's {frames} frames")
        return x_f[a:b].mean(axis=0)
    if not 0 <= int(neutral) < frames:
        raise ValueError(f"neutral frame {neutral} is not inside the take's {frames} frames")
    return x_f[int(neutral)].copy()


@dataclass(frozen=True)
class Directions:
    """Per-point principal directions.

    Attributes
    ----------
    axis : (N, 3) float64
        ``u_n``, unit eigenvector of the largest eigenvalue (sign as ``eigh`` returns it).
    magnitude : (N,) float64
        ``m_n = sqrt(largest eigenvalue)``.
    """

    axis: np.ndarray
    magnitude: np.ndarray


def covariances(x_f: np.ndarray, x0: np.ndarray) -> np.ndarray:
    """The (N, 3, 3) covariances of ``D_n(t) = X_f(t, n) - X0(n)`` over frames (mean removed, divisor T)."""
    frames, points, _ = x_f.shape
    cov = np.empty((points, 3, 3))
    step = max(1, _CHUNK_VALUES // (3 * frames))
    for lo in range(0, points, step):
        d = x_f[:, lo : lo + step] - x0[lo : lo + step]
        d -= d.mean(axis=0)
        cov[lo : lo + step] = np.einsum("tni,tnj->nij", d, d) / frames
    return cov


class CovarianceOverflowError(ArithmeticError):
    """Covariances that are not finite (samples too large to square): ``points`` are the points' indices."""

    def __init__(self, points: np.ndarray):
        self.points = points
        super().__init__(f"the covariance of {points.size} point(s) is not finite")


def principal_directions(x_f: np.ndarray, x0: np.ndarray) -> Directions:
    """``u_n`` and ``m_n`` for every point at once (batched ``eigh``, SPEC step 4).

    Raises
    ------
    CovarianceOverflowError
        When a point's covariance overflows (samples near 1e154 or beyond), before ``eigh`` sees it.
    """
    with np.errstate(over="ignore", invalid="ignore"):
        cov = covariances(x_f, x0)
    bad = np.flatnonzero(~np.isfinite(cov).all(axis=(1, 2)))
    if bad.size:
        raise CovarianceOverflowError(bad)
    values, vectors = np.linalg.eigh(cov)
    magnitude = np.sqrt(np.clip(values[:, -1], 0.0, None))
    return Directions(axis=np.ascontiguousarray(vectors[:, :, -1]), magnitude=magnitude)


def moving_points(magnitude: np.ndarray, static_ratio: float) -> np.ndarray:
    """(N,) bool: points whose ``m_n > static_ratio * max m`` (none when nothing moves)."""
    top = magnitude.max() if magnitude.size else 0.0
    if top <= 0.0:
        return np.zeros(magnitude.shape, dtype=bool)
    return magnitude > static_ratio * top
