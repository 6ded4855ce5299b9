"""Portable goldens of both methods: today's runs against ``tests/data/goldens.json`` and ``goldens.npz``.

``python -m tools.make_goldens`` wrote them (its docstring says when to re-run it). For ``method="paper"`` and the
refined default, on the bundled sample, offline over the whole take, offline at two horizons and the stream at
the same horizons are each compared with what they decided and produced then: the decisions exactly, the
output's decimated frames to 1e-9 of the motion range. No hash is compared: another CPU's numpy rounds eigh,
einsum and the splines differently in the last bits, so the output's bytes differ while the method does not
(today's and the golden's hashes appear in the failure messages, as information).
"""

from __future__ import annotations

import numpy as np
import pytest

import offline
from tools import make_goldens as goldens

SPECS = goldens.specs()
STREAMS = [s for s in SPECS if s.kind == "stream"]

# Frames: 1e-9 of the motion range (the largest distance a coordinate travels in the take: 3.18 cm here). The
# float64 error of the path (stabilisation, filter, eigh, splines) is ~1e-11 of the range across CPUs (6e-14 between
# two OpenBLAS kernels on one machine), and the stream differs from offline by ~1e-13 of it: 1e-9 leaves 100x margin
# over the first, yet catches a real change: a wind-up 1e-6 larger moves the kept frames by 1e-8 to 3e-7 of the
# range, the ratio 1/3 -> 0.3334 by 2e-6 to 4e-4.
FRAME_TOL = 1e-9
# Decisions: ints, strings and booleans exactly; floats (window times in frames, source frames, gains) to 1e-9 of
# max(1, |value|). They come out of a few spline evaluations and root solves on the graphs and differ across CPUs
# by ~1e-13 relative (1.5e-13 between commit c094a7c's golden, made on another machine, and today); the ratio
# change moves them by 1e-4.
DECISION_TOL = 1e-9


@pytest.fixture(scope="module")
def golden() -> tuple[dict, dict[str, np.ndarray]]:
    return goldens.load()  # np.load(allow_pickle=False)


@pytest.fixture(scope="module")
def take() -> offline.Take:
    return goldens.read_sample()


@pytest.fixture(scope="module")
def runs(take):
    """Today's run of a spec, each made once per module (the models learned once per method)."""
    models: dict[str, offline.Model] = {}
    done: dict[str, goldens.Run] = {}

    def get(spec):
        if spec.name not in done:
            done[spec.name] = goldens.run(spec, take, models)
        return done[spec.name]

    return get


def test_the_golden_holds_both_methods_offline_and_streamed_at_every_horizon(golden, take):
    meta, arrays = golden
    assert offline.Settings().method == "refined"  # so the refined runs are the default's
    assert goldens.DECISION_TOL == DECISION_TOL and goldens.FRAME_TOL == FRAME_TOL  # compare applies these
    assert list(meta["runs"]) == [s.name for s in SPECS] and set(arrays) == set(meta["runs"])
    assert {s.method for s in SPECS} == {"paper", "refined"}
    for method in ("paper", "refined"):
        mine = [s for s in SPECS if s.method == method]
        assert [(s.kind, s.horizon) for s in mine if s.horizon is None] == [("offline", None)]
        horizons = {(s.horizon, s.live) for s in mine if s.horizon is not None}
        assert len(horizons) >= 2 and any(live > 0 for _, live in horizons)
        for h, live in horizons:
            assert {s.kind for s in mine if (s.horizon, s.live) == (h, live)} == {"offline", "stream"}
    assert meta["take"]["shape"] == list(take.positions.shape)
    assert meta["take"]["motion_range"] == pytest.approx(goldens.motion_range(take.positions), rel=1e-12)
    for s in SPECS:
        entry = meta["runs"][s.name]
        kept = goldens.kept_frames(s, take.frames)
        assert entry["first_frame"] == kept[0] and meta["stride"] == goldens.STRIDE
        assert arrays[s.name].dtype == np.float64 and arrays[s.name].shape == (kept.size, take.points, 3)
        assert entry["decisions"]["targets"], s.name  # every run anticipates something
        assert all(t["method"] == s.method for t in entry["decisions"]["targets"])


@pytest.mark.parametrize("spec", SPECS, ids=[s.name for s in SPECS])
def test_run_decides_and_moves_as_its_golden(golden, runs, spec):
    meta, arrays = golden
    entry = meta["runs"][spec.name]
    out = runs(spec)
    hashes = f"sha256 today {goldens.digest(out.positions)[:16]}, golden {entry['sha256'][:16]} (information)"
    problems = goldens.differences(entry["decisions"], goldens.decisions(spec, out), spec.name)
    assert not problems, "\n".join([hashes, *problems[:20]])
    assert out.positions.shape == tuple(entry["shape"]), hashes
    scale = meta["take"]["motion_range"]
    got = out.positions[goldens.kept_frames(spec, out.positions.shape[0])]
    diff = float(np.abs(got - arrays[spec.name]).max()) / scale
    assert diff <= FRAME_TOL, f"{spec.name}: {diff:.3g} of the motion range from the golden; {hashes}"


@pytest.mark.parametrize("spec", STREAMS, ids=[s.name for s in STREAMS])
def test_the_stream_equals_offline_at_its_horizon(take, runs, spec):
    # The stream decides and blends frame by frame from its rings: a second implementation of the same method,
    # which agrees with offline at its horizon on every frame (not only the golden's) and on every decision.
    twin = goldens.Spec(spec.method, "offline", spec.horizon, spec.live)
    stream, off = runs(spec), runs(twin)
    assert stream.positions.shape == off.positions.shape == take.positions.shape
    problems = goldens.differences(
        goldens.decisions(twin, off)["targets"], goldens.decisions(spec, stream)["targets"], spec.name
    )
    assert not problems, "\n".join(problems[:20])
    diff = float(np.abs(stream.positions - off.positions).max()) / goldens.motion_range(take.positions)
    assert diff <= FRAME_TOL, f"{spec.name}: {diff:.3g} of the motion range from offline at its horizon"
