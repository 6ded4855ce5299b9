"""Filtering the animation (paper 4.1, SPEC step 2).

The default is Bruderlin and Williams' multiresolution filter: a dilated 5-tap binomial kernel applied
level after level to the undecimated signal, each band ``L_k = G_k - G_{k+1}`` scaled by its gain. Those are
symmetric (zero phase), so a frame's value waits for ``r_f`` frames after it. The causal choice for a live show is
the One Euro filter (Casiez, Roussel, Vogel, CHI 2012), reach 0: each frame's value from the frames up to it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TypeGuard

import numpy as np
from scipy import ndimage

W = np.array([1.0, 4.0, 6.0, 4.0, 1.0]) / 16.0
BINOMIAL = np.array([1.0, 2.0, 1.0]) / 4.0  # reach 1: the live floor r_f + 2 is 3 frames (100 ms at 30 fps)
KINDS = ("mrf", "gaussian", "binomial", "oneeuro", "none")
# The One Euro filter's parameters are bounded so that its cutoff 2 pi (min_cutoff + beta / scale |dx|) stays
# finite for any finite speed a take can have.
MAX_CUTOFF_HZ, MAX_BETA, MIN_SCALE, MAX_SCALE = 1e6, 1e6, 1e-9, 1e12
SLAB_VALUES = 1 << 22  # values filtered at once by apply_filter(out=...): bounds its temporary (32 MB)


@dataclass(frozen=True)
class FilterSpec:
    """Which filter, with its parameters.

    Attributes
    ----------
    kind : str
        "mrf" (multiresolution, the default), "gaussian", "binomial" (``[1 2 1] / 4``, reach 1: the smallest
        smoothing filter, for a live lookahead of 3 frames), "oneeuro" (causal, reach 0: a live lookahead of 2
        frames, and at a given lookahead ``r_f`` frames more seen) or "none".
    gains : tuple[float, ...]
        Band gains ``g_0 .. g_{K-1}`` for "mrf"; ``(0, 1)`` is one pass of the 5-tap kernel.
    sigma : float
        Standard deviation in frames for "gaussian".
    min_cutoff, beta, d_cutoff : float
        The One Euro filter's parameters: the cutoff at rest in Hz, how fast it opens with speed (Hz per motion
        range per second: ``beta / scale`` is the filter's own beta), the cutoff of its speed estimate in Hz.
    scale : float
        The motion range ``beta`` is given in: the calibration take's largest peak-to-peak over frames of any
        coordinate, set when a model is learned (1 until then).
    """

    kind: str = "mrf"
    gains: tuple[float, ...] = (0.0, 1.0)
    sigma: float = 1.0
    min_cutoff: float = 10.0
    beta: float = 30.0
    d_cutoff: float = 1.0
    scale: float = 1.0

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"filter must be one of {', '.join(map(repr, KINDS))}, got {self.kind!r}")
        if self.kind == "mrf" and len(self.gains) == 0:
            raise ValueError("mrf needs at least one gain")
        if self.kind == "gaussian" and not self.sigma > 0:
            raise ValueError(f"sigma must be positive, got {self.sigma}")
        for name, lo, hi in (
            ("min_cutoff", 0.0, MAX_CUTOFF_HZ),
            ("d_cutoff", 0.0, MAX_CUTOFF_HZ),
            ("scale", 0.0, MAX_SCALE),
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not (isinstance(value, int | float) and lo < value <= hi):
                raise ValueError(f"the One Euro filter's {name} must be a number in ({lo:g}, {hi:g}], got {value!r}")
        if isinstance(self.beta, bool) or not (isinstance(self.beta, int | float) and 0 <= self.beta <= MAX_BETA):
            raise ValueError(f"the One Euro filter's beta must be a number in [0, {MAX_BETA:g}], got {self.beta!r}")
        if self.scale < MIN_SCALE:
            raise ValueError(f"the One Euro filter's scale must be at least {MIN_SCALE:g}, got {self.scale!r}")

    @property
    def causal(self) -> bool:
        """Whether a frame's value comes from the frames up to it only (a state carried from frame to frame)."""
        return self.kind == "oneeuro"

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
        d: dict = {"kind": self.kind, "gains": list(self.gains), "sigma": self.sigma}
        if self.causal:
            d.update(min_cutoff=self.min_cutoff, beta=self.beta, d_cutoff=self.d_cutoff, scale=self.scale)
        return d

    @classmethod
    def from_json(cls, d: dict) -> FilterSpec:
        """The spec :meth:`to_json` wrote (a model's settings); ValueError for a value of the wrong type."""
        gains = d.get("gains")
        if not isinstance(gains, list) or not all(_is_number(g) for g in gains):
            raise ValueError(f"filter gains must be a list of numbers, got {gains!r}")
        kind, sigma = d.get("kind"), d.get("sigma")
        if not isinstance(kind, str) or not _is_number(sigma):
            raise ValueError(f"the filter must have a kind (text) and a sigma (a number), got {d!r}")
        euro = {k: d[k] for k in ONE_EURO_FIELDS if k in d}
        if not all(_is_number(v) for v in euro.values()):
            raise ValueError(f"the One Euro filter's parameters must be numbers, got {euro!r}")
        return cls(
            kind=kind,
            gains=tuple(float(g) for g in gains),
            sigma=float(sigma),
            **{k: float(v) for k, v in euro.items()},
        )


def _is_number(v: object) -> TypeGuard[int | float]:
    return isinstance(v, int | float) and not isinstance(v, bool)


ONE_EURO_FIELDS = ("min_cutoff", "beta", "d_cutoff", "scale")


def motion_range(x: np.ndarray) -> float:
    """The largest peak-to-peak over frames of any coordinate of ``x`` (T, ...), 1 for a still take: the
    One Euro filter's `FilterSpec.scale`."""
    flat = np.asarray(x).reshape(len(x), -1)
    top = float(np.ptp(flat, axis=0).max()) if flat.size else 0.0
    return min(max(top, MIN_SCALE), MAX_SCALE) if 0 < top < math.inf else 1.0


class OneEuro:
    """The One Euro filter over many coordinates at once, a frame at a time (Casiez's reference implementation,
    vectorised): the speed ``dx = (x - y_prev) fps`` against the last output, low-passed at ``d_cutoff``; the
    value low-passed at ``min_cutoff + beta |dx^|``; the first frame passes as it is.

    Parameters
    ----------
    spec : FilterSpec
        kind "oneeuro".
    fps : float
    speed : (M,) float64 | None
        The low-passed speed to go on from (the state after some frames), None at the first frame.
    """

    def __init__(self, spec: FilterSpec, fps: float, speed: np.ndarray | None = None):
        self.fps = float(fps)
        # The smoothing factor 1 / (1 + T_e^-1 tau) = k c / (k c + fps), with k c = 2 pi (min_cutoff + beta |dx^|).
        self.k_min = 2.0 * math.pi * float(spec.min_cutoff)
        self.k_beta = 2.0 * math.pi * float(spec.beta) / float(spec.scale)
        self.speed_alpha = _alpha(float(spec.d_cutoff), self.fps)
        self.speed = speed
        self.scratch = np.empty((2, 0))
        self._rows = tuple(self.scratch)  # the scratch's two rows, as views made once

    def step(self, x: np.ndarray, previous: np.ndarray | None, out: np.ndarray) -> None:
        """The filtered frame into ``out`` (M,) from frame ``x`` (M,) and the previous output (None at the first
        frame); ``out`` may be ``x``, never ``previous``. In place, on two scratch rows: ``y = y_prev + a (x -
        y_prev)`` and ``dx^ += a_d (dx - dx^)``, the reference's two low passes rearranged."""
        if previous is None or self.speed is None:
            self.speed = np.zeros_like(x)
            np.copyto(out, x)
            return
        if self.scratch.shape[1] != x.size:
            self.scratch = np.empty((2, x.size))
            self._rows = tuple(self.scratch)
        d, t = self._rows
        np.subtract(x, previous, out=d)
        np.multiply(d, self.fps, out=t)
        t -= self.speed
        t *= self.speed_alpha
        self.speed += t
        np.abs(self.speed, out=t)
        t *= self.k_beta
        t += self.k_min  # k c
        d *= t
        t += self.fps
        d /= t  # a (x - y_prev)
        np.add(previous, d, out=out)


def _alpha(cutoff, fps: float):
    """The smoothing factor of a first-order low pass at ``cutoff`` Hz sampled at ``fps``, as the reference
    writes it: ``1 / (1 + tau / T_e)``."""
    tau = 1.0 / (2.0 * math.pi * cutoff)
    return 1.0 / (1.0 + tau / (1.0 / fps))


def _one_euro(x: np.ndarray, spec: FilterSpec, fps: float, out: np.ndarray) -> np.ndarray:
    """The One Euro filter along axis 0 into ``out`` (which may be ``x``), a frame after the other. Frames are
    read and written as rows of C-ordered arrays (a strided or Fortran-ordered ``out`` is written through one)."""
    src = np.ascontiguousarray(x)
    dst = out if out.flags.c_contiguous else np.empty(x.shape)
    flat, rows = src.reshape(len(x), -1), dst.reshape(len(x), -1)
    f = OneEuro(spec, fps)
    for t in range(len(x)):
        f.step(flat[t], rows[t - 1] if t else None, rows[t])
    if dst is not out:
        np.copyto(out, dst)
    return out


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


def apply_filter(
    x: np.ndarray, spec: FilterSpec, out: np.ndarray | None = None, fps: float | None = None
) -> np.ndarray:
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
    fps : float | None
        The frame rate; needed by the One Euro filter (its cutoffs are in Hz).

    Returns
    -------
    (T, ...) float64: ``out``, or a new array when it is None (an exact copy when the filter does nothing: all
    gains 1, or "none").
    """
    x = np.asarray(x, dtype=np.float64)
    if spec.causal:
        if fps is None:
            raise ValueError("the One Euro filter needs the frame rate")
        if out is not None and (out.shape != x.shape or out.dtype != np.float64):
            raise ValueError(f"out must be a float64 array of shape {x.shape}, got {out.dtype} {out.shape}")
        return _one_euro(x, spec, fps, np.empty(x.shape) if out is None else out)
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
