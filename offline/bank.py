"""The bank (SPEC steps 8 and 10): the anticipation candidates a model keeps, complete expressions of the calibration
take with the whole face at their peaks."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

BANK_KEYS = ("component", "sign", "start", "end", "peak", "value", "duration", "displacement", "rise_peak", "held")


@dataclass
class Bank:
    """Anticipation candidates: complete expressions and the whole face at their peaks.

    Attributes
    ----------
    component, sign : (B,) int64
    start, end, peak, value, duration : (B,) float64
        ``s, e, t_i, G(t_i), I~_i``.
    rise_peak : (B,) float64
        ``t_p``, the refined method's key pose (R10).
    held : (B,) bool
        Whether the expression holds after its key pose (R1's test for a fast rise, `offline.rise.holds`): the
        calibration's evidence that a fast rise of its component and sign is an action, not a blink (S5).
    displacement : (B, N, 3) float64
        ``X_f~(t_i) - X0``.
    """

    component: np.ndarray
    sign: np.ndarray
    start: np.ndarray
    end: np.ndarray
    peak: np.ndarray
    value: np.ndarray
    duration: np.ndarray
    displacement: np.ndarray
    rise_peak: np.ndarray = None  # type: ignore[assignment]  # None: the peaks stand in (set in __post_init__)
    held: np.ndarray = None  # type: ignore[assignment]  # None: none known to hold (set in __post_init__)

    def __post_init__(self) -> None:
        if self.rise_peak is None:  # a bank without key poses: its peaks stand in
            self.rise_peak = np.array(self.peak, dtype=np.float64)
        if self.held is None:  # a bank saved before it was kept: no expression is known to hold
            self.held = np.zeros(np.shape(self.component), dtype=bool)

    @property
    def size(self) -> int:
        return int(self.component.size)

    @classmethod
    def empty(cls, points: int) -> Bank:
        z = np.empty(0)
        return cls(z.astype(np.int64), z.astype(np.int64), z, z, z, z, z, np.empty((0, points, 3)), z, z.astype(bool))
