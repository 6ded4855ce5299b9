"""Filtering the animation (paper 4.1, SPEC step 2).

The default is Bruderlin and Williams' multiresolution filter: a dilated 5-tap binomial kernel applied
level after level to the undecimated signal, each band ``L_k = G_k - G_{k+1}`` scaled by its gain.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

W = np.array([1.0, 4.0, 6.0, 4.0, 1.0]) / 16.0
# Points filtered at once: bounds the temporaries of a level to a slice of the take.
_CHUNK_VALUES = 1 << 21


@dataclass(frozen=True)
class FilterSpec:
    """Which filter, with its parameters.

    Attributes
    ----------
    kind : str
        "mrf" (multiresolution, the default), "gaussian" or "none".
    gains : tuple[float, ...]
        Band gains ``g_0 .. g_{K-1}`` for "mrf"; ``(0, 1)`` is one pass of the 5-tap kernel.
    sigma : float
        Standard deviation in frames for "gaussian".
    """

    kind: str = "mrf"
    gains: tuple[float, ...] = (0.0, 1.0)
    sigma: float = 1.0

    def __post_init__(self) -> None:
        if self.kind not in ("mrf", "gaussian", "none"):
            raise ValueError(f"filter must be 'mrf', 'gaussian' or 'none', got {self.kind!r}")
        if self.kind == "mrf" and len(self.gains) == 0:
            raise ValueError("mrf needs at least one gain")
        if self.kind == "gaussian" and not self.sigma > 0:
            raise ValueError(f"sigma must be positive, got {self.sigma}")

    @property
    def reach(self) -> int:
        """The half-width ``r_f`` of the impulse response, in frames."""
        if self.kind == "mrf":
            changed = [k for k, g in enumerate(self.gains) if g != 1.0]
            return 2 * (2 ** (changed[-1] + 1) - 1) if changed else 0
        if self.kind == "gaussian":
            return int(math.ceil(4.0 * self.sigma))
        return 0

    def to_json(self) -> dict:
        return {"kind": self.kind, "gains": list(self.gains), "sigma": self.sigma}

    @classmethod
    def from_json(cls, d: dict) -> FilterSpec:
        return cls(kind=d["kind"], gains=tuple(float(g) for g in d["gains"]), sigma=float(d["sigma"]))


def dilated_kernel(k: int) -> np.ndarray:
    """The 5-tap kernel ``w`` with ``2^k - 1`` zeros between taps (level ``k``)."""
    step = 2**k
    kernel = np.zeros(4 * step + 1)
    kernel[::step] = W
    return kernel


def _mrf(x: np.ndarray, gains: tuple[float, ...]) -> np.ndarray:
    """``G_0 + sum_k (g_k - 1) L_k`` along axis 0; terms with ``g_k = 1`` are skipped (bit-exact identity)."""
    top = max((k for k, g in enumerate(gains) if g != 1.0), default=-1)
    out = x.copy()
    g_k = x
    for k in range(top + 1):
        g_next = ndimage.correlate1d(g_k, dilated_kernel(k), axis=0, mode="reflect")
        if gains[k] != 1.0:
            out += (gains[k] - 1.0) * (g_k - g_next)
        g_k = g_next
    return out


def apply_filter(x: np.ndarray, spec: FilterSpec) -> np.ndarray:
    """Filter a take along time.

    Parameters
    ----------
    x : (T, ...) float
        Samples, time first (a take ``(T, N, 3)`` or a graph ``(T, C)``).
    spec : FilterSpec

    Returns
    -------
    (T, ...) float64, a new array. Edges are half-sample symmetric (``d c b a | a b c d``).
    """
    x = np.asarray(x, dtype=np.float64)
    if spec.kind == "none" or spec.reach == 0:
        return x.copy()
    if spec.kind == "mrf" and spec.reach == 2 and spec.gains[0] == 0.0:
        # The default, one pass of w: G_0 + (0 - 1)(G_0 - G_1) = G_1, with no temporaries.
        return ndimage.correlate1d(x, W, axis=0, mode="reflect")
    flat = x.reshape(x.shape[0], -1)
    out = np.empty_like(flat)
    step = max(1, _CHUNK_VALUES // max(1, x.shape[0]))
    for lo in range(0, flat.shape[1], step):
        part = flat[:, lo : lo + step]
        if spec.kind == "mrf":
            out[:, lo : lo + step] = _mrf(part, spec.gains)
        else:
            out[:, lo : lo + step] = ndimage.gaussian_filter1d(
                part, spec.sigma, axis=0, mode="reflect", truncate=spec.reach / spec.sigma
            )
    return out.reshape(x.shape)
