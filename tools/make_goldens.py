"""Write the portable golden data of both methods: ``tests/data/goldens.json`` and ``tests/data/goldens.npz``.

The take is the bundled sample (``offline/data/animface_cheeks_sample.npz``) stabilised on the forehead and the
nose top. For ``method="paper"`` and ``method="refined"`` (the default) it is run offline over the whole take
(infinite horizon), offline at each horizon of ``HORIZONS`` with a model learned on the take, and through the
stream (``stream.processor.Processor``, pushed whole, then closed) at the same horizons. Each run records

- its decisions (``goldens.json``): every target's fields that say what was decided (the trigger, the window,
  the winner, the source, the gain and, for the refined method, its bound and the points it moves) and, offline,
  every skipped trigger as ``[component, start, reason]``;
- its output, decimated (``goldens.npz``, float64, all points): every ``STRIDE``-th frame, run ``k`` of a
  method from frame ``k * STRIDE // 5``, so that a method's five runs together sample every sixth frame;
- the SHA-256 of its whole output, as information only: another CPU's numpy rounds eigh, einsum and the
  splines differently in the last bits, so the bytes change while the method does not.

``tests/test_goldens.py`` runs the same runs and compares them with the golden as ``compare`` does: decisions
exactly (floats to ``DECISION_TOL``), frames to ``FRAME_TOL`` of the input's motion range.

Run from the repository root::

    python -m tools.make_goldens [--paper-changed]

Re-run it when a change is meant to alter the refined method's output (a new default, a fixed bug) and commit
the new files with that change: the diff of ``goldens.json`` shows which decisions moved. Nothing else calls
for a re-run: on any machine an unchanged tree reproduces the files within the tolerances. The paper method is
kept as it was before the refined method (commit c094a7c), so the script refuses to write paper runs that differ
from the golden in place unless ``--paper-changed`` says that this is intended.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import platform
import subprocess
from dataclasses import dataclass

import numpy as np
import scipy

import offline
from offline.report import plan_target
from stream.processor import Processor
from tools.common import ROOT

SAMPLE = ROOT / "offline" / "data" / "animface_cheeks_sample.npz"
JSON_PATH = ROOT / "tests" / "data" / "goldens.json"
NPZ_PATH = ROOT / "tests" / "data" / "goldens.npz"
FACE_REFS = ("ForeHead_M", "ForeHead_L", "ForeHead_R", "NoseTop")
METHODS = ("paper", "refined")
HORIZONS = ((12, 0), (30, 3))  # (lookahead L, live additions)
STRIDE = 30  # 24 of the sample's 720 frames per run: the ten runs' frames take 230 kB
# Where the paper runs come from (information; every re-run holds them to the golden in place).
PAPER_ORIGIN = (
    "the paper method as at commit c094a7c (before the refined method): its decisions were checked against that "
    "commit's golden (tests/data/paper_golden.json, since replaced by this file) to 1e-9, and its output against "
    "that commit's output, run on the machine that first wrote this file, to 0 ulps"
)

# Tolerances (tests/test_goldens.py says more). The float64 error of the whole path (stabilisation, filter, eigh,
# splines, root solves) across CPUs is ~1e-11 of the motion range on the frames and ~1e-13 relative on the decisions'
# floats; a real change moves them far more (ratio 1/3 -> 0.3334: frames by 2e-6 to 4e-4 of the motion range,
# decisions by 1e-4; a wind-up 1e-6 larger: frames by 1e-8 to 3e-7).
DECISION_TOL = 1e-9  # of max(1, |value|): frame times (tens to hundreds of frames) and gains (0.1 - 2)
FRAME_TOL = 1e-9  # of the input's motion range

# The report fields that say what a target decided (SPEC 13, R9, R11); scores, costs and candidates are the
# reasons for it and stay out, so that a tie broken the same way by a different margin is no change.
TARGET_FIELDS = {
    "paper": (
        "method",
        "frame",
        "trigger",
        "window",
        "anticipation_end",
        "winner",
        "source_frame",
        "alpha",
        "participants",
    ),
    "refined": (
        "method",
        "frame",
        "trigger",
        "onset",
        "anticipation_end",
        "peak",
        "decided_at",
        "winner",
        "vote_winner",
        "source",
        "source_frame",
        "alpha",
        "bound",
        "estimated_peak",
        "participants",
        "points_moved",
    ),
}


@dataclass(frozen=True)
class Spec:
    """One golden run: a method, offline or the stream, and a horizon (None: the whole take)."""

    method: str
    kind: str  # "offline" or "stream"
    horizon: int | None = None
    live: int = 0

    @property
    def name(self) -> str:
        where = self.kind if self.horizon is None else f"{self.kind}_h{self.horizon}_live{self.live}"
        return f"{self.method}.{where}"


@dataclass
class Run:
    """A run's output ``(T, N, 3)`` and its decisions (``skipped`` is None for the stream, which keeps none)."""

    positions: np.ndarray
    targets: list[dict]
    skipped: list[dict] | None


def specs() -> list[Spec]:
    """Every golden run, per method: offline over the whole take, then offline and the stream at each horizon."""
    out = []
    for method in METHODS:
        out.append(Spec(method, "offline"))
        for horizon, live in HORIZONS:
            out += [Spec(method, "offline", horizon, live), Spec(method, "stream", horizon, live)]
    return out


def phase(spec: Spec) -> int:
    """The first frame kept of a run: run ``k`` of its method starts at ``k * STRIDE // 5``."""
    same = [s for s in specs() if s.method == spec.method]
    return same.index(spec) * STRIDE // 5


def read_sample() -> offline.Take:
    return offline.read_take(SAMPLE)


def motion_range(positions: np.ndarray) -> float:
    """The largest peak-to-peak over frames of any coordinate (as ``tools/quality.py``)."""
    return float(np.ptp(positions, axis=0).max())


def run(spec: Spec, take: offline.Take, models: dict[str, offline.Model]) -> Run:
    """One golden run; ``models`` caches the model learned on the take per method."""
    if spec.horizon is None:
        res = offline.anticipate(take, stabilize=FACE_REFS, method=spec.method)
        return Run(res.positions, res.report["targets"], res.report["skipped"])
    if spec.method not in models:
        models[spec.method] = offline.learn(take, stabilize=FACE_REFS, method=spec.method)
    model = models[spec.method]
    if spec.kind == "offline":
        res = offline.anticipate(take, model, horizon=spec.horizon, live=spec.live)
        return Run(res.positions, res.report["targets"], res.report["skipped"])
    proc = Processor(model, spec.horizon, live=spec.live)
    head = proc.push(take.positions)
    events = list(proc.events)
    tail = proc.close()
    events += proc.events
    return Run(np.concatenate([head, tail]), [plan_target(e.plan, model) for e in events], None)


def decisions(spec: Spec, out: Run) -> dict:
    """The decisions of a run as JSON values: its targets' ``TARGET_FIELDS`` and (offline) its skipped triggers."""
    fields = TARGET_FIELDS[spec.method]
    got: dict = {"targets": [{k: t[k] for k in fields} for t in out.targets]}
    if out.skipped is not None:
        got["skipped"] = [_skip(k) for k in out.skipped]
    return json.loads(json.dumps(got))  # the form the file holds (tuples as lists)


def _skip(k: dict) -> list:
    """``[component, start, reason]`` of a trigger left out; ``[None, frame, reason]`` for an explicit frame that
    points at no expression."""
    x = k["trigger"]
    return [None, k["frame"], k["reason"]] if x is None else [x["component"], x["start"], k["reason"]]


def digest(positions: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(positions, dtype=np.float64).tobytes()).hexdigest()


def kept_frames(spec: Spec, frames: int) -> np.ndarray:
    return np.arange(phase(spec), frames, STRIDE)


def differences(want, got, where: str = "") -> list[str]:
    """Where two decision records differ: ints, strings, booleans and None exactly, floats to ``DECISION_TOL``."""
    if isinstance(want, dict) and isinstance(got, dict):
        if set(want) != set(got):
            return [f"{where}: keys {sorted(want)} != {sorted(got)}"]
        return [d for k in want for d in differences(want[k], got[k], f"{where}.{k}")]
    if isinstance(want, list) and isinstance(got, list):
        if len(want) != len(got):
            return [f"{where}: {len(got)} entries, the golden has {len(want)}"]
        return [d for i, (w, g) in enumerate(zip(want, got, strict=True)) for d in differences(w, g, f"{where}[{i}]")]
    floats = isinstance(want, float) or isinstance(got, float)
    numbers = all(isinstance(v, int | float) and not isinstance(v, bool) for v in (want, got))
    if floats and numbers:
        if math.isfinite(want) and abs(got - want) <= DECISION_TOL * max(1.0, abs(want)):
            return []
        return [f"{where}: {got!r}, the golden has {want!r} (difference {got - want:.3g})"]
    return [] if type(want) is type(got) and want == got else [f"{where}: {got!r}, the golden has {want!r}"]


def compare(spec: Spec, entry: dict, frames: np.ndarray, out: Run, scale: float) -> list[str]:
    """Where a run differs from its golden (``entry`` from the JSON, ``frames`` from the NPZ): decisions as
    ``differences``, the kept frames to ``FRAME_TOL * scale``; the largest frame difference is in the message."""
    problems = differences(entry["decisions"], decisions(spec, out), spec.name)
    if out.positions.shape != tuple(entry["shape"]):
        return [*problems, f"{spec.name}: output shape {out.positions.shape}, the golden has {entry['shape']}"]
    diff = float(np.abs(out.positions[kept_frames(spec, out.positions.shape[0])] - frames).max())
    if not diff <= FRAME_TOL * scale:
        problems.append(f"{spec.name}: frames differ by {diff / scale:.3g} of the motion range (at most {FRAME_TOL})")
    return problems


def load() -> tuple[dict, dict[str, np.ndarray]]:
    """The golden in place: the JSON and the NPZ's arrays (read without pickle)."""
    meta = json.loads(JSON_PATH.read_text())
    with np.load(NPZ_PATH, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    return meta, arrays


def dump(value, depth: int = 0) -> str:
    """JSON with one line per target and per skipped trigger (5 levels down), so that a diff shows which moved."""
    nested = isinstance(value, dict) or (isinstance(value, list) and any(isinstance(v, dict | list) for v in value))
    if depth >= 5 or not nested or not value:
        return json.dumps(value)
    pad = " " * (depth + 1)
    if isinstance(value, dict):
        items = [f"{pad}{json.dumps(k)}: {dump(v, depth + 1)}" for k, v in value.items()]
        return "{\n" + ",\n".join(items) + "\n" + " " * depth + "}"
    return "[\n" + ",\n".join(f"{pad}{dump(v, depth + 1)}" for v in value) + "\n" + " " * depth + "]"


def _git(*args: str) -> str:
    try:
        return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def build() -> tuple[dict, dict[str, np.ndarray], dict[str, Run]]:
    """Run every spec; return the JSON, the NPZ's arrays and the runs."""
    take = read_sample()
    scale = motion_range(take.positions)
    models: dict[str, offline.Model] = {}
    runs = {s.name: run(s, take, models) for s in specs()}
    meta = {
        "about": "python -m tools.make_goldens: decisions exactly, frames decimated; the sha256 fields are information",
        "provenance": {
            "commit": _git("rev-parse", "HEAD"),
            # Changes to the code the runs go through, not yet committed at that commit.
            "uncommitted_changes": _git("status", "--porcelain", "--", "offline", "stream", "tools") != "",
            "numpy": np.__version__,
            "scipy": scipy.__version__,
            "python": platform.python_version(),
            "machine": platform.machine(),
            "paper": PAPER_ORIGIN,
        },
        "take": {
            "path": SAMPLE.relative_to(ROOT).as_posix(),
            "stabilize": list(FACE_REFS),
            "shape": list(take.positions.shape),
            "motion_range": scale,
        },
        "stride": STRIDE,
        "runs": {},
    }
    arrays = {}
    for s in specs():
        out = runs[s.name]
        meta["runs"][s.name] = {
            "method": s.method,
            "kind": s.kind,
            "horizon": s.horizon,
            "live": s.live,
            "first_frame": phase(s),
            "shape": list(out.positions.shape),
            "sha256": digest(out.positions),
            "decisions": decisions(s, out),
        }
        arrays[s.name] = np.ascontiguousarray(out.positions[kept_frames(s, out.positions.shape[0])], dtype=np.float64)
    return meta, arrays, runs


def changes(runs: dict[str, Run], scale: float) -> dict[str, list[str]]:
    """Per run, where it differs from the golden in place (``compare``); empty when there is no golden yet."""
    if not (JSON_PATH.exists() and NPZ_PATH.exists()):
        return {}
    old, old_arrays = load()
    out = {}
    for s in specs():
        entry = old["runs"].get(s.name)
        problems = (
            ["not in the golden"] if entry is None else compare(s, entry, old_arrays[s.name], runs[s.name], scale)
        )
        if problems:
            out[s.name] = problems
    return out


def write(meta: dict, arrays: dict[str, np.ndarray]) -> None:
    JSON_PATH.parent.mkdir(parents=True, exist_ok=True)
    JSON_PATH.write_text(dump(meta) + "\n")
    np.savez_compressed(NPZ_PATH, **arrays)
    size = JSON_PATH.stat().st_size + NPZ_PATH.stat().st_size
    print(f"wrote {JSON_PATH.relative_to(ROOT)} and {NPZ_PATH.relative_to(ROOT)} ({size / 1000:.0f} kB)")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--paper-changed", action="store_true", help="write paper runs that differ from the golden")
    args = parser.parse_args(argv)
    meta, arrays, runs = build()
    scale = meta["take"]["motion_range"]
    for s in specs():
        line = f"{s.name}: {len(runs[s.name].targets)} targets, sha256 {meta['runs'][s.name]['sha256'][:16]}"
        if s.kind == "stream":
            twin = runs[Spec(s.method, "offline", s.horizon, s.live).name]
            gap = float(np.abs(runs[s.name].positions - twin.positions).max()) / scale
            line += f", {gap:.3g} of the motion range from offline at its horizon"
        print(line)
    changed = changes(runs, scale)
    for name, problems in changed.items():
        print(f"{name} differs from the golden in place:\n  " + "\n  ".join(problems[:10]))
    if any(name.startswith("paper.") for name in changed) and not args.paper_changed:
        print("the paper method is frozen: nothing written (--paper-changed if this is intended)")
        return 1
    write(meta, arrays)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
