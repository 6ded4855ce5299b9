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
BINOMIAL = np.array([1.0, 2.0, 1.0]) / 4.0  # reach 1: the live floor r_f + 2 is 3 frames (100 ms at 30 fps)
KINDS = ("mrf", "gaussian", "binomial", "none")
SLAB_VALUES = 1 << 22  # values filtered at once by apply_filter(out=...): bounds its temporary (32 MB)


@dataclass(frozen=True)
class FilterSpec:
    """Which filter, with its parameters.

    Attributes
    ----------
    kind : str
        "mrf" (multiresolution, the default), "gaussian", "binomial" (``[1 2 1] / 4``, reach 1: the smallest
        smoothing filter, for a live lookahead of 3 frames) or "none".
    gains : tuple[float, ...]
        Band gains ``g_0 .. g_{K-1}`` for "mrf"; ``(0, 1)`` is one pass of the 5-tap kernel.
    sigma : float
        Standard deviation in frames for "gaussian".
    """

    kind: str = "mrf"
    gains: tuple[float, ...] = (0.0, 1.0)
    sigma: float = 1.0

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"filter must be one of {', '.join(map(repr, KINDS))}, got {self.kind!r}")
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
        if self.kind == "binomial":
            return 1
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


def impulse_response(spec: FilterSpec) -> np.ndarray:
    """The filter as correlation taps ``h`` (2 r_f + 1,): ``X_f(t) = sum_i h[i] x(t - r_f + i)``.

    Taken from the definition itself (the dilated levels, or the gaussian) applied to an impulse; the filter is
    linear, shift-invariant and symmetric, so these taps over the half-sample symmetric extension are the whole
    filter, edges included. Offline and the stream both filter with them.
    """
    r = spec.reach
    impulse = np.zeros((4 * r + 3, 1))
    impulse[2 * r + 1] = 1.0
    if spec.kind == "mrf":
        response = _mrf(impulse, spec.gains)[:, 0]
    elif spec.kind == "gaussian":
        response = ndimage.gaussian_filter1d(impulse[:, 0], spec.sigma, mode="reflect", truncate=r / spec.sigma)
    elif spec.kind == "binomial":
        response = ndimage.correlate1d(impulse[:, 0], BINOMIAL, mode="reflect")
    else:
        response = impulse[:, 0]
    c = 2 * r + 1
    return np.array([response[c + r - i] for i in range(2 * r + 1)])


def apply_filter(x: np.ndarray, spec: FilterSpec, out: np.ndarray | None = None) -> np.ndarray:
    """Filter a take along time with the filter's taps (edges half-sample symmetric, ``d c b a | a b c d``).

    Parameters
    ----------
    x : (T, ...) float
        Samples, time first (a take ``(T, N, 3)`` or a graph ``(T, C)``).
    spec : FilterSpec
    out : (T, ...) float64 array | None
        Where the result goes: ``x`` itself (filtered in place) or an array that does not overlap it. It is
        written a slab of columns at a time (``x[:, lo:hi]``, at most `SLAB_VALUES` values), each filtered
        whole before it is written, so the only temporary is one slab; the values are those of ``out=None``,
        bit for bit (each time series is filtered on its own).

    Returns
    -------
    (T, ...) float64: ``out``, or a new array when it is None (an exact copy when the filter does nothing: all
    gains 1, or "none").
    """
    x = np.asarray(x, dtype=np.float64)
    if out is None:
        if spec.reach == 0:
            return x.copy()
        return ndimage.correlate1d(x, impulse_response(spec), axis=0, mode="reflect")
    if out.shape != x.shape or out.dtype != np.float64:
        raise ValueError(f"out must be a float64 array of shape {x.shape}, got {out.dtype} {out.shape}")
    if spec.reach == 0:
        if out is not x:
            np.copyto(out, x)
        return out
    taps = impulse_response(spec)
    if x.ndim == 1:
        out[:] = ndimage.correlate1d(x, taps, axis=0, mode="reflect")
        return out
    step = max(1, SLAB_VALUES // max(1, math.prod(x.shape[:1] + x.shape[2:])))
    for lo in range(0, x.shape[1], step):
        out[:, lo : lo + step] = ndimage.correlate1d(x[:, lo : lo + step], taps, axis=0, mode="reflect")
    return out
