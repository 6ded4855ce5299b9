"""The learned model (SPEC step 8): the bank, the model's arrays and their checks, the live buffers it implies, the
model brought to another take's point order, units and frame rate, and its file, saved without pickle."""

from __future__ import annotations

import functools
import json
import math
import os
from dataclasses import dataclass, replace

import numpy as np

from offline.bank import BANK_KEYS, Bank
from offline.errors import TakeError
from offline.files import check_input
from offline.formats.archive import Archive, ArchiveError, human
from offline.formats.common import atomic_output
from offline.graph.projection import PoseProjection
from offline.model_file import ARRAYS, FORMAT, VERSION, read_arrays, read_meta
from offline.settings import Settings, is_int, is_number
from offline.take import MAX_FPS

__all__ = ["MAX_LIVE_BYTES", "Model"]

MAX_LIVE_BYTES = 1 << 30  # the live processor's buffers that a model implies (`Model.live_bytes`)


@dataclass
class Model:
    """What SPEC step 8 keeps of a calibration take.

    Attributes
    ----------
    x0 : (N, 3) float64
        Neutral pose (stabilised, filtered).
    axis : (N, 3) float64
        Signed principal directions.
    magnitude : (N,) float64
        ``m_n``.
    label : (N,) int64
        Component of each point; -1 for static points and points left out of the analysis.
    analysed : (N,) bool
        False for points left out (missing in more than half of the calibration's frames).
    strength, amplitude : (C,) float64
        Seed ``m_n`` and ``A_c = max |G_c|``.
    seeds : (C,) int64
    reference : (K, 3) float64 | None
        Stabilisation reference points in the neutral pose (raw, before filtering); None without.
    reference_index : (K,) int64
    fps : float
    names : list[str] | None
    units : str
    frames : int
        Length of the calibration take.
    settings : Settings
    bank : Bank
    a_max, size_scale : float
        The refined method's largest acceleration (R6) and largest trigger size (R1) of the calibration take.
    upper : (N,) float64 | None
        A blendshape model's (``units == "weight"``) B2 bounds, ``max(1, the channel's calibration maximum)``.
    """

    x0: np.ndarray
    axis: np.ndarray
    magnitude: np.ndarray
    label: np.ndarray
    analysed: np.ndarray
    strength: np.ndarray
    amplitude: np.ndarray
    seeds: np.ndarray
    reference: np.ndarray | None
    reference_index: np.ndarray
    fps: float
    names: list[str] | None
    units: str
    frames: int
    settings: Settings
    bank: Bank
    a_max: float = float("nan")  # the largest per-point acceleration of the calibration take (R6's accel bound)
    size_scale: float = float("nan")  # the largest trigger size of the calibration take (R1's size floor)
    upper: np.ndarray | None = None  # (N,) a weight model's B2 bounds, max(1, calibration maximum); None for points

    @property
    def components(self) -> int:
        return int(self.amplitude.size)

    @property
    def points(self) -> int:
        return int(self.x0.shape[0])

    @functools.cached_property
    def projection(self) -> PoseProjection:
        """``G = P x - b`` for one pose (``graph.PoseProjection``), built once."""
        return PoseProjection(self.x0, self.axis, self.label, self.components)

    def graph_values(self, displacement: np.ndarray) -> np.ndarray:
        """``G_c`` of a pose given as its displacement from neutral (N, 3) -> (C,)."""
        return self.projection(displacement, offset=False)

    @functools.cached_property
    def bank_graph_values(self) -> np.ndarray:
        """``G_c`` of every bank face (B, C), computed once (the gain reads them, SPEC 11)."""
        out = np.empty((self.bank.size, self.components))
        for face, row in zip(self.bank.displacement, out, strict=True):
            self.projection(face, out=row, offset=False)
        return out

    def members(self, c: int) -> np.ndarray:
        return np.flatnonzero(self.label == c)

    def save(self, path: str | os.PathLike) -> None:
        """Write the model as ``.npz`` with its metadata as JSON inside (atomically, no pickle).

        The file gets the permissions ``open()`` would give it (0o666 less the umask), via `atomic_output`.
        """
        meta = {
            "format": FORMAT,
            "version": VERSION,
            "fps": self.fps,
            "names": self.names,
            "units": self.units,
            "frames": self.frames,
            "settings": self.settings.to_json(),
            "a_max": self.a_max,
            "size_scale": self.size_scale,
        }
        arrays = {
            "x0": self.x0,
            "axis": self.axis,
            "magnitude": self.magnitude,
            "label": self.label,
            "analysed": self.analysed,
            "strength": self.strength,
            "amplitude": self.amplitude,
            "seeds": self.seeds,
            "reference": self.reference if self.reference is not None else np.empty((0, 3)),
            "reference_index": self.reference_index,
            "meta": np.array(json.dumps(meta)),
        }
        if self.upper is not None:
            arrays["upper"] = self.upper
        for key in BANK_KEYS:
            arrays[f"bank_{key}"] = getattr(self.bank, key)
        with atomic_output(path) as tmp, open(tmp, "wb") as fh:
            np.savez(fh, **arrays)  # type: ignore[arg-type]  # numpy's stub types **kwds as its bool options; every member here is an array

    @classmethod
    def load(cls, path: str | os.PathLike) -> Model:
        """Read a model written by :meth:`save`, trusting nothing in it.

        The format and version are checked; every array's shape and dtype is checked from the archive's
        ``.npy`` headers against the sizes the model's points, components, bank and references imply (and the
        whole against `archive.memory_budget`) before any is read; then :meth:`check` checks the values.

        Raises
        ------
        TakeError
            One line naming the file: no such file, not a regular file (a FIFO, a device: refused before it is
            opened), not a model file (not a zip archive, no metadata, another format), another version, or a
            damaged model (what is wrong: "label holds 99 at [5]; the model has components 0..14 (or -1)").
        """
        source = str(path)
        check_input(path, missing="no such model file")  # a FIFO would block open() for ever
        try:
            archive = Archive(path)
        except ArchiveError as exc:
            raise TakeError(source, f"not a model file ({exc})") from None
        except OSError as exc:
            raise TakeError(source, f"cannot read the model file ({exc.strerror or exc})") from None
        with archive:
            try:
                meta = read_meta(archive, source)
                arrays = read_arrays(archive, meta)
            except TakeError:
                raise
            except (ArchiveError, ValueError) as exc:
                raise TakeError(source, f"damaged model file ({exc})") from None
        try:
            model = cls._from_arrays(arrays, meta)
            model.check()
        except TakeError:
            raise
        except (KeyError, TypeError, ValueError) as exc:
            what = str(exc) if isinstance(exc, ValueError) else f"{type(exc).__name__}: {exc}"
            raise TakeError(source, f"damaged model file ({' '.join(what.split())})") from None
        return model

    @classmethod
    def _from_arrays(cls, arrays: dict, meta: dict) -> Model:
        # A model saved before the refined method has no key poses: its peaks stand in.
        arrays.setdefault("bank_rise_peak", arrays["bank_peak"])
        dtypes = {"iu": np.int64, "b": np.bool_, "f": np.float64}
        arrays = {k: v.astype(dtypes[ARRAYS[k][1]]) if k in ARRAYS else v for k, v in arrays.items()}
        # One saved before the bank kept which expressions hold knows none to (`Bank.held`).
        bank = Bank(**{k: arrays[f"bank_{k}"] for k in BANK_KEYS if f"bank_{k}" in arrays})
        reference = arrays["reference"] if arrays["reference"].size else None
        return cls(
            x0=arrays["x0"],
            axis=arrays["axis"],
            magnitude=arrays["magnitude"],
            label=arrays["label"],
            analysed=arrays["analysed"],
            strength=arrays["strength"],
            amplitude=arrays["amplitude"],
            seeds=arrays["seeds"],
            reference=reference,
            reference_index=arrays["reference_index"],
            fps=float(meta["fps"]),
            names=meta["names"],
            units=meta["units"],
            frames=int(meta["frames"]),
            settings=Settings.from_json(meta["settings"]),
            bank=bank,
            a_max=float(meta.get("a_max", math.nan)),
            size_scale=float(meta.get("size_scale", math.nan)),
            upper=arrays.get("upper"),
        )

    def check(self) -> None:
        """Raise ValueError unless every array agrees with the others and holds values this program can use.

        Shapes (``N`` points, ``C`` components, ``B`` bank entries, ``K`` references), indices inside the model
        (labels, seeds, references, bank components), finite values (amplitudes and magnitudes at least 0),
        signs of +-1, the frame rate in (0, `MAX_FPS`], the names, and the buffers the settings imply
        (:meth:`live_bytes` at most `MAX_LIVE_BYTES`). :meth:`load` calls it; a model built by `learn` passes.
        """
        n, c, b = self.points, self.components, self.bank.size
        k = 0 if self.reference is None else int(np.shape(self.reference)[0])
        bank = self.bank
        shapes = {
            "x0": (self.x0, (n, 3)),
            "axis": (self.axis, (n, 3)),
            "magnitude": (self.magnitude, (n,)),
            "label": (self.label, (n,)),
            "analysed": (self.analysed, (n,)),
            "strength": (self.strength, (c,)),
            "seeds": (self.seeds, (c,)),
            "reference_index": (self.reference_index, (k,)),
            "reference": (self.reference if self.reference is not None else np.empty((0, 3)), (k, 3)),
            "bank_displacement": (bank.displacement, (b, n, 3)),
            **{f"bank_{key}": (getattr(bank, key), (b,)) for key in BANK_KEYS if key != "displacement"},
        }
        for name, (a, shape) in shapes.items():
            if np.shape(a) != shape:
                raise ValueError(
                    f"{name} has shape {np.shape(a)}, expected {shape} (for {n} points, {c} components, "
                    f"{b} bank entries, {k} references)"
                )
        if not (is_number(self.fps) and 0 < self.fps <= MAX_FPS):
            raise ValueError(f"fps must lie in (0, {MAX_FPS:g}], got {self.fps!r}")
        if not (is_int(self.frames) and self.frames >= 1):
            raise ValueError(f"frames must be a whole number of at least 1, got {self.frames!r}")
        if not isinstance(self.units, str):
            raise ValueError(f"units must be text, got {self.units!r}")
        if self.names is not None:
            if not (isinstance(self.names, list) and all(isinstance(v, str) for v in self.names)):
                raise ValueError("names must be a list of texts")
            if len(self.names) != n or len(set(self.names)) != n:
                raise ValueError(
                    f"names must be {n} different texts, got {len(self.names)} ({len(set(self.names))} different)"
                )
        for name in (
            "x0",
            "axis",
            "strength",
            "reference",
            "bank_start",
            "bank_end",
            "bank_peak",
            "bank_value",
            "bank_rise_peak",
            "bank_displacement",
        ):
            a = shapes[name][0]
            if not np.isfinite(a).all():
                raise ValueError(f"{name} holds a non-finite value ({_first(~np.isfinite(a), a)})")
        for name, a in (("magnitude", self.magnitude), ("amplitude", self.amplitude), ("bank_duration", bank.duration)):
            bad = ~(np.isfinite(a) & (a >= 0))
            if bad.any():
                raise ValueError(f"{name} must hold finite values of at least 0, got {_first(bad, a)}")
        for name, a, lo, hi, what in (
            ("label", self.label, -1, c - 1, f"components 0..{c - 1} (or -1)"),
            ("seeds", self.seeds, 0, n - 1, f"points 0..{n - 1}"),
            ("reference_index", self.reference_index, 0, n - 1, f"points 0..{n - 1}"),
            ("bank_component", bank.component, 0, c - 1, f"components 0..{c - 1}"),
        ):
            bad = (a < lo) | (a > hi)
            if bad.any():
                raise ValueError(f"{name} holds {_first(bad, a)}; the model has {what}")
        if (np.abs(bank.sign) != 1).any():
            raise ValueError(f"bank_sign holds {_first(np.abs(bank.sign) != 1, bank.sign)}; signs are -1 and 1")
        if (bank.end < bank.start).any():
            raise ValueError(f"a bank entry ends before it starts ({_first(bank.end < bank.start, bank.start)})")
        if b > c * self.frames:
            raise ValueError(f"a bank of {b} expressions from {c} components over {self.frames} frames")
        for name, v in (("a_max", self.a_max), ("size_scale", self.size_scale)):
            if not (is_number(v) and (math.isnan(v) or 0 <= v < math.inf)):
                raise ValueError(f"{name} must be a number of at least 0 (or absent), got {v!r}")
        if (self.units == "weight") != (self.upper is not None):
            raise ValueError("a model of blendshape weights (units 'weight') has B2's bounds 'upper', and only it")
        if self.upper is not None:
            if np.shape(self.upper) != (n,):
                raise ValueError(f"upper has shape {np.shape(self.upper)}, expected {(n,)}")
            bad = ~(np.isfinite(self.upper) & (self.upper >= 1.0))
            if bad.any():
                raise ValueError(f"upper must hold finite values of at least 1, got {_first(bad, self.upper)}")
        if self.live_bytes() > MAX_LIVE_BYTES:
            th = self.settings.thresholds
            raise ValueError(
                f"its settings imply live buffers of {human(self.live_bytes())} (max_expression "
                f"{th.max_expression_s:g} s at {self.fps:g} fps, {n} points); at most "
                f"{human(MAX_LIVE_BYTES)}"
            )

    def live_bytes(self) -> int:
        """An upper bound on the bytes of the live processor's buffers for this model, without the lookahead's own
        frames: the filter's window (``4 r_f + 12`` poses), the filtered poses a blend or a live face reads back
        (the wind-up, ``max(rho, max_anticipation / max_expression)``, plus a capped view), and the graph samples
        (two capped views and R2's onset search)."""
        st = self.settings
        cap = st.thresholds.max_expression_s * self.fps
        onset = st.refined.onset_max_s * self.fps
        wind_up = max(st.ratio * cap, st.refined.max_anticipation_s * self.fps)
        poses = 4 * st.filter.reach + 12 + wind_up + cap + 10
        samples = 2 * cap + onset + 16
        return int(math.ceil(8 * (3 * self.points * poses + self.components * samples)))

    # ------------------------------------------------------------------------ the model brought to another take

    def reordered(self, names: list[str]) -> Model:
        """The model with its points in the order of `names`, a permutation of its own names (a new model)."""
        own = {name: j for j, name in enumerate(self.names or [])}
        perm = np.array([own[name] for name in names], dtype=np.int64)  # new point i is old point perm[i]
        inverse = np.empty_like(perm)
        inverse[perm] = np.arange(perm.size)
        bank = replace(self.bank, displacement=self.bank.displacement[:, perm])
        return replace(
            self,
            x0=self.x0[perm],
            axis=self.axis[perm],
            magnitude=self.magnitude[perm],
            label=self.label[perm],
            analysed=self.analysed[perm],
            seeds=inverse[self.seeds],
            reference_index=inverse[self.reference_index],
            names=list(names),
            bank=bank,
            upper=None if self.upper is None else self.upper[perm],
        )

    def rescaled(self, factor: float, units: str) -> Model:
        """The model in other length units: every length (poses, ``m_n``, ``A_c``, the bank's values and faces,
        ``a_max``, the size scale, the One Euro filter's motion range) times `factor` (10 from cm to mm); the other
        settings are shares and seconds."""
        bank = replace(self.bank, value=self.bank.value * factor, displacement=self.bank.displacement * factor)
        spec = self.settings.filter
        return replace(
            self,
            settings=replace(self.settings, filter=replace(spec, scale=spec.scale * factor))
            if spec.causal
            else self.settings,
            x0=self.x0 * factor,
            magnitude=self.magnitude * factor,
            strength=self.strength * factor,
            amplitude=self.amplitude * factor,
            reference=None if self.reference is None else self.reference * factor,
            units=units,
            bank=bank,
            a_max=self.a_max * factor,
            size_scale=self.size_scale * factor,
        )

    def retimed(self, fps: float) -> Model:
        """The model at another frame rate: the bank's frames and durations scaled by ``fps / self.fps``, ``a_max``
        (per frame squared) by its inverse square, and the calibration's length; thresholds are in seconds. The
        filter keeps its taps (it is defined in frames; the One Euro filter's cutoffs are in Hz)."""
        r = fps / self.fps
        b = self.bank
        bank = replace(
            b,
            start=b.start * r,
            end=b.end * r,
            peak=b.peak * r,
            duration=b.duration * r,
            rise_peak=None if b.rise_peak is None else b.rise_peak * r,
        )
        return replace(
            self, fps=float(fps), frames=max(1, round(self.frames * r)), bank=bank, a_max=self.a_max / (r * r)
        )


def _first(bad: np.ndarray, a: np.ndarray) -> str:
    """The first offending value of `a` where `bad`, with its index, for a message: "99 at [5]"."""
    at = tuple(int(i) for i in np.argwhere(bad)[0])
    return f"{a[at].item()!r} at {list(at)}"
