"""The live processor against offline at the same horizon (SPEC 15-17), frame for frame."""

from __future__ import annotations

import numpy as np
import pytest

from offline import Take, anticipate, learn, read_take
from offline.graph.pieces import local_pieces, piece_roots
from offline.graph.projection import animation_graphs
from offline.model import Model
from stream.processor import Processor

FACE_REFS = ("ForeHead_M", "ForeHead_L", "ForeHead_R", "NoseTop")


def bump(t: np.ndarray, c: float, w: float) -> np.ndarray:
    return np.where(np.abs(t - c) < w, 0.5 * (1 + np.cos(np.pi * (t - c) / w)), 0.0)


def synthetic(frames: int = 700, seed: int = 11, head: bool = False) -> Take:
    """Groups of points along their own directions with bumps of both signs; optional head motion."""
    rng = np.random.default_rng(seed)
    t = np.arange(frames, dtype=np.float64)
    base = rng.normal(size=(15, 3)) * 4.0
    x = np.repeat(base[None], frames, axis=0)
    dirs = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    for g in range(3):
        centres = np.sort(rng.uniform(30, frames - 30, size=7))
        signal = sum(rng.choice([-1.0, 1.0]) * rng.uniform(0.4, 1.0) * bump(t, c, rng.uniform(8, 40)) for c in centres)
        x[:, 5 * g : 5 * g + 4] += signal[:, None, None] * dirs[g]
    x += rng.normal(scale=1e-3, size=x.shape)
    if head:
        angle = 0.05 * np.sin(t / 40.0)
        rot = np.zeros((frames, 3, 3))
        rot[:, 0, 0] = rot[:, 1, 1] = np.cos(angle)
        rot[:, 0, 1], rot[:, 1, 0] = -np.sin(angle), np.sin(angle)
        rot[:, 2, 2] = 1.0
        x = np.einsum("tij,tnj->tni", rot, x) + np.stack([np.sin(t / 30), 0 * t, 0 * t], axis=1)[:, None]
    names = [f"p{i}" for i in range(15)]
    return Take(x, 60.0, names=names)


def run_stream(model: Model, take: Take, lookahead: int, live: int = 0, batches=None):
    proc = Processor(model, lookahead, live=live)
    out, events = [], []
    if batches is None:
        for frame in take.positions:
            out.append(proc.push(frame))
            events += proc.events
    else:
        lo = 0
        for size in batches:
            out.append(proc.push(take.positions[lo : lo + size]))
            events += proc.events
            lo += size
        assert lo == take.frames
    out.append(proc.close())
    events += proc.events
    return np.concatenate(out), events


def assert_same(model, take, lookahead, live=0):
    offline = anticipate(take, model, horizon=lookahead, live=live)
    frames, events = run_stream(model, take, lookahead, live)
    assert frames.shape == take.positions.shape
    motion = np.ptp(offline.analysis.x_f)
    np.testing.assert_allclose(frames, offline.positions, rtol=0, atol=1e-9 * motion)
    # Plans in time order (the refined method decides those of one frame in size order).
    got = sorted(((e.plan.window.start, e.plan.winner, e.plan.source_frame) for e in events), key=lambda g: g[0])
    want = sorted(((p.window.start, p.winner, p.source_frame) for p in offline.plans), key=lambda g: g[0])
    assert len(got) == len(want)
    for g, w in zip(got, want, strict=True):
        assert g[1] == w[1]
        assert abs(g[0] - w[0]) <= 1e-9
        assert (g[2] is None and w[2] is None) or abs(g[2] - w[2]) <= 1e-9
    return len(want)


# The quick loop (-m "not slow") keeps the shortest, a middle and a whole-take lookahead; the whole suite all five.
LOOKAHEADS = [4, pytest.param(12, marks=pytest.mark.slow), 30, pytest.param(60, marks=pytest.mark.slow), 10_000]


@pytest.mark.parametrize("method", ["paper", "refined"])
@pytest.mark.parametrize("live", [0, 3])
@pytest.mark.parametrize("lookahead", LOOKAHEADS)
def test_stream_equals_offline_on_synthetic_takes(lookahead, live, method):
    take = synthetic(head=True)
    calibration = synthetic(seed=12, head=True)
    refs = ("p4", "p9", "p14", "p13")  # points outside every moving group
    model = learn(calibration, stabilize=refs, method=method)
    planned = assert_same(model, take, lookahead, live)
    own = learn(take, stabilize=refs, method=method)
    planned += assert_same(own, take, lookahead, live)
    if lookahead >= 12:
        assert planned > 0


REAL = [
    ("AnimFace_Cheeks", "AnimFace_Eyebrows"),
    ("AnimFace_Eyebrows", "AnimFace_Cheeks"),
    ("AnimFace_Eyebrows", "AnimFace_Eyebrows"),
]


@pytest.mark.slow
@pytest.mark.parametrize("method", ["paper", "refined"])
@pytest.mark.parametrize("calibration,replay", REAL)
def test_stream_equals_offline_on_real_takes(shared_data, calibration, replay, method):
    cal = read_take(shared_data / "animface" / f"{calibration}.npz")
    take = read_take(shared_data / "animface" / f"{replay}.npz")
    model = learn(cal, stabilize=FACE_REFS, method=method)
    planned = 0
    for lookahead, live in [(4, 0), (12, 4), (30, 0), (60, 4), (take.frames + 50, 0)]:
        planned += assert_same(model, take, lookahead, live)
    assert planned > 0


def test_latency_is_exactly_the_lookahead():
    take = synthetic(200)
    model = learn(take)
    lookahead = 12
    proc = Processor(model, lookahead)
    for j, frame in enumerate(take.positions):
        out = proc.push(frame)
        # Output k leaves when input k + L arrives: nothing before input L, then one per input.
        assert out.shape[0] == (1 if j >= lookahead else 0), j
        assert proc.emitted == max(0, j - lookahead + 1)
    rest = proc.close()
    assert rest.shape[0] == lookahead
    assert proc.close().shape[0] == 0
    with pytest.raises(RuntimeError):
        proc.push(take.positions[0])


def test_take_shorter_than_the_lookahead_leaves_at_close():
    take = synthetic(200)
    model = learn(take)
    short = Take(take.positions[:25], take.fps)
    proc = Processor(model, 60)
    assert all(proc.push(f).shape[0] == 0 for f in short.positions)
    out = proc.close()
    offline = anticipate(short, model, horizon=60)
    np.testing.assert_allclose(out, offline.positions, rtol=0, atol=1e-12)


def test_uneven_batches_equal_frame_by_frame():
    take = synthetic()
    model = learn(take)
    one, ev1 = run_stream(model, take, 20)
    sizes = [1, 7, 3, 50, 2, 200, 1, 1, 97]
    sizes.append(take.frames - sum(sizes))
    many, ev2 = run_stream(model, take, 20, batches=sizes)
    np.testing.assert_array_equal(one, many)
    assert [e.plan.window.start for e in ev1] == [e.plan.window.start for e in ev2]


@pytest.mark.parametrize("lookahead", [12, 30])
def test_components_are_the_graph_values_of_the_frames_that_leave(lookahead):
    # Each frame's G_c, blended or not, projected here from the frame itself (no stabilisation: the output is
    # in the model's frame).
    take = synthetic()
    model = learn(take)
    proc = Processor(model, lookahead)
    frames, comps = [], []
    for frame in take.positions:
        frames.append(proc.push(frame))
        comps += proc.components
        assert len(proc.components) == len(frames[-1])
    frames.append(proc.close())
    comps += proc.components
    frames = np.concatenate(frames)
    want = animation_graphs(frames, model.x0, model.axis, model.label, model.components)
    np.testing.assert_allclose(np.array(comps), want, rtol=0, atol=1e-9 * model.amplitude.max())
    offline = anticipate(take, model, horizon=lookahead)
    assert offline.plans, "the take must have blended frames for this to test them"


def test_blended_frames_projected_point_by_point_are_projected_whole():
    # A model projected point by point (a large face) keeps each frame's per-point terms and re-projects a blended
    # frame only where its windows wrote: its graph values are those of the whole frame's projection, to the bit.
    take = synthetic()
    model = learn(take)
    model.projection.dense = None  # the per-point path, as for thousands of points
    proc = Processor(model, 6)
    blended = 0
    frames = [*take.positions, None]
    for frame in frames:
        out = proc.push(frame) if frame is not None else proc.close()
        blended += sum(
            any(p.window.onset <= proc.emitted - len(out) + i <= p.window.last for p in proc.plans)
            for i in range(len(out))
        )
        for y, g in zip(out, proc.components, strict=True):
            assert g.tobytes() == model.projection(y).tobytes()
    assert blended > 20


def test_lookahead_below_reach_plus_two_is_refused():
    model = learn(synthetic(200))
    with pytest.raises(ValueError, match="at least r_f \\+ 2"):
        Processor(model, 3)


def test_state_does_not_grow_with_the_stream():
    take = synthetic(600)
    model = learn(take)
    proc = Processor(model, 30, live=2)
    sizes = []
    for _rep in range(6):
        for frame in take.positions:
            proc.push(frame)
        sizes.append(
            (
                sum(len(t.closed) for t in proc.seg.trackers),
                sum(len(r) for r in proc.seg.recent),
                len(proc.seg.undecided),
                len(proc.plans),
                len(proc.pool.faces),
            )
        )
    # Ring buffers are preallocated; the lists stay bounded by what the lookahead and the cap can hold.
    assert max(s[0] for s in sizes) <= 3 * model.components * 8
    assert max(s[1] for s in sizes) <= 3 * model.components * 8
    assert max(s[4] for s in sizes) <= 2 * 2 * model.components
    assert sizes[-1][0] <= sizes[1][0] + 3 * model.components


def test_the_rings_pieces_are_built_once_as_they_would_be_built_each_time():
    # FilterStage keeps each graph piece once its tangents are final; what a decision reads is the pieces built
    # from the ring's samples with numpy.gradient tangents, to the bit, across the ring's wrap.
    take = synthetic(900)
    model = learn(take)
    proc = Processor(model, 6)
    filt = proc.filt
    rng = np.random.default_rng(3)
    checked = 0
    for frame in take.positions:
        proc.push(frame)
        known_end = filt.filtered - 2
        lo_held = filt.g.oldest + 2
        if known_end - lo_held < 4 or rng.uniform() > 0.3:
            continue
        c = int(rng.integers(model.components))
        lo = rng.uniform(lo_held, known_end - 2)
        hi = rng.uniform(lo, known_end)
        got = filt.pieces(c, lo, hi, known_end)
        first = int(got.x[0])
        end = first + got.c.shape[1]
        g = filt.g.block(first - 1, end + 2)[:, c]
        want = local_pieces(g[1:-1], np.gradient(g)[1:-1], first)
        assert got.c.tobytes() == want.c.tobytes()
        critical = piece_roots(want.c, np.arange(first, end, dtype=np.float64))
        assert got.critical is not None and got.critical.tobytes() == critical.tobytes()
        checked += 1
    assert checked > 100 and filt.filtered > 2 * filt.g.capacity


def test_the_streams_at_level_rule_is_the_offline_one():
    # The stream applies segments.lifted_classes component by component in Python: compare the two on every
    # combination of neighbour classes, with values exactly at, inside and beyond the band.
    from offline.graph.segments import lifted_classes, raw_classes

    model = learn(synthetic(200))
    proc = Processor(model, 12)
    delta = proc.seg.delta
    rng = np.random.default_rng(3)
    for _ in range(300):
        choice = rng.integers(0, 5, size=delta.size)
        values = np.choose(choice, [delta, -delta, 0.5 * delta, 2 * delta, -2 * delta])
        prev = rng.integers(-1, 2, size=delta.size)
        nxt = rng.integers(-1, 2, size=delta.size)
        cls = raw_classes(values, delta)
        proc.seg._raw[0], proc.seg._raw[1], proc.seg._raw[2] = prev.tolist(), cls.tolist(), nxt.tolist()
        proc.seg._values[1] = values.tolist()
        want = lifted_classes(prev, cls, nxt, values, delta)
        assert proc.seg.lifted(1) == want.tolist()
    assert proc.seg._levels >= set(delta.tolist())


# --- regressions found in review ---------------------------------------------------------------------------


def wide_filter_model(**kw):
    from offline.filtering import FilterSpec

    base = synthetic()
    take30 = Take(base.positions, 30.0, names=base.names)
    return take30, learn(take30, filter=FilterSpec("gaussian", sigma=4.0), **kw)  # reach 16 frames


@pytest.mark.parametrize("frames", [228, 256, 330])
def test_stream_equals_offline_with_a_wide_filter(frames):
    # At close the last L frames are read with the whole take filtered: further back than while pushing.
    take30, model = wide_filter_model()
    take = Take(take30.positions[:frames], 30.0, names=take30.names)
    assert model.settings.filter.reach == 16
    for lookahead in (18, 30):
        assert_same(model, take, lookahead)


def test_a_rise_decided_late_reads_its_extreme_inside_what_the_stream_holds():
    # The bundled weight take played forth and back at L = 10: an estimated rise decided late had its top 39
    # frames before the decision frame, older than the stream keeps, and the show stopped (IndexError).
    from offline import read_take
    from stream.weight_demo import weight_sample_path

    take = read_take(weight_sample_path())
    n = take.frames
    order = list(range(n)) + list(range(n - 2, 0, -1)) + list(range(n // 2))
    looped = Take(take.positions[order], take.fps, names=take.names, units=take.units)
    assert_same(learn(take), looped, 10)


def test_stream_equals_offline_with_the_binomial_filter_at_its_floor():
    # Reach 1: the floor r_f + 2 is 3 frames, 100 ms at 30 fps.
    from offline.filtering import FilterSpec

    base = synthetic()
    model = learn(base, filter=FilterSpec("binomial"))
    assert model.settings.filter.reach == 1
    for lookahead in (3, 6):
        assert_same(model, base, lookahead)


@pytest.mark.parametrize("live", [0, 3])
def test_stream_equals_offline_with_the_one_euro_filter(live):
    # Causal, reach 0: the floor is 2 frames, and at a lookahead L the stream sees L frames past the one it emits.
    from offline.filtering import FilterSpec

    base = synthetic(head=True)
    model = learn(base, filter=FilterSpec("oneeuro"))
    assert model.settings.filter.reach == 0
    assert model.settings.filter.scale == pytest.approx(np.ptp(base.positions.reshape(base.frames, -1), axis=0).max())
    for lookahead in (2, 6):
        assert_same(model, base, lookahead, live=live)
    out, _ = run_stream(model, base, 6, live=live, batches=[1, 5, 200, 3, base.frames - 209])
    np.testing.assert_allclose(out, anticipate(base, model, horizon=6, live=live).positions, rtol=0, atol=1e-9)


def test_stream_equals_offline_with_the_one_euro_filter_on_the_bundled_weight_take():
    from offline.filtering import FilterSpec
    from stream.weight_demo import weight_sample_path

    take = read_take(weight_sample_path())
    model = learn(take, filter=FilterSpec("oneeuro"))
    assert assert_same(model, take, 3) > 0


def test_take_shorter_than_a_long_lookahead_with_a_wide_filter():
    from offline.graph.segments import Thresholds

    base = synthetic()
    from offline.filtering import FilterSpec

    model = learn(base, filter=FilterSpec("gaussian", sigma=4.0), thresholds=Thresholds(max_expression_s=0.3))
    short = Take(base.positions[:59], base.fps, names=base.names)
    proc = Processor(model, 60)
    for frame in short.positions:
        proc.push(frame)
    out = proc.close()
    offline = anticipate(short, model, horizon=60)
    np.testing.assert_allclose(out, offline.positions, rtol=0, atol=1e-9 * np.ptp(offline.analysis.x_f))


@pytest.mark.parametrize("live", [0, 3])
def test_a_long_segment_below_the_amplitude_threshold_is_decided_once(live):
    # One component held inside (0.07 A, above the 0.05 A band, below amp_ratio 0.1 A) for far longer than the
    # cap and the graph ring: offline finds no expression there, nor may the stream.
    cal = synthetic()
    model = learn(cal)
    c, frames = 0, 900
    t = np.arange(frames)
    ramp = np.clip((t - 100) / 10, 0, 1) * np.clip((800 - t) / 10, 0, 1)
    x = np.repeat(model.x0[None], frames, axis=0)
    x += np.random.default_rng(0).normal(scale=1e-6, size=x.shape)
    members = model.label == c
    x[:, members] += (0.07 * model.amplitude[c] * ramp)[:, None, None] * model.axis[members][None]
    take = Take(x, cal.fps, names=cal.names)
    assert_same(model, take, 12, live)
    proc = Processor(model, 12, live=live)
    for frame in take.positions:
        proc.push(frame)
    proc.close()
    offline = anticipate(take, model, horizon=12, live=live)
    assert proc.expressions_seen == sum(len(per) for per in offline.analysis.expressions)


def two_point_model(fps: float = 60.0) -> Model:
    """A model by hand: point c is component c, its axis x; amplitudes 20, so the band is exactly +-1."""
    from offline.bank import Bank
    from offline.settings import Settings

    n = 2
    axis = np.zeros((n, 3))
    axis[:, 0] = 1.0
    faces = np.zeros((2, n, 3))
    faces[0, 0, 0] = faces[1, 1, 0] = -10.0
    bank = Bank(
        np.array([0, 1]),
        np.array([-1, -1]),
        np.array([5.0, 5.0]),
        np.array([25.0, 25.0]),
        np.array([15.0, 15.0]),
        np.array([-10.0, -10.0]),
        np.array([20.0, 20.0]),
        faces,
    )
    return Model(
        x0=np.zeros((n, 3)),
        axis=axis,
        magnitude=np.ones(n),
        label=np.array([0, 1]),
        analysed=np.ones(n, dtype=bool),
        strength=np.ones(2),
        amplitude=np.array([20.0, 20.0]),
        seeds=np.array([0, 1]),
        reference=None,
        reference_index=np.empty(0, dtype=np.int64),
        fps=fps,
        names=None,
        units="mm",
        frames=100,
        settings=Settings(method="paper"),
        bank=bank,
    )


def test_a_start_exactly_on_a_frame_is_decided_before_a_later_one_in_the_same_interval():
    # Component 1 leaves the band exactly at frame i (its filtered value there is exactly the level 1.0: raw
    # 0, 0, 1, 2, 2 under taps 1, 4, 6, 4, 1 / 16), component 0 inside (i, i + 1): both in one interval.
    # Component 1 triggers at frame i, component 0 at i + 1: the stream must see both in that order.
    model = two_point_model()
    assert 0.05 * 20.0 == 1.0
    i, frames = 40, 160
    t = np.arange(frames, dtype=np.float64)
    x = np.zeros((frames, 2, 3))
    one = np.zeros(frames)
    one[i : i + 3] = [1.0, 2.0, 2.0]
    one[i + 3 : i + 20] = np.linspace(3.0, 16.0, 17)
    one[i + 20 : i + 40] = np.linspace(16.0, 0.0, 20)
    x[:, 1, 0] = one
    x[:, 0, 0] = np.clip(np.minimum(0.5 + (t - i), 12.0 - 0.5 * (t - i - 12)), 0.0, None)  # through 1 after i
    take = Take(x, model.fps)
    offline = anticipate(take, model, horizon=12)
    assert offline.analysis.graphs[i, 1] == 1.0 and offline.analysis.graphs[i + 1, 0] > 1.0
    starts = sorted(
        (s.start, c) for c, per in enumerate(offline.analysis.segments) for s in per if s.sign != 0 and s.start_crossing
    )
    assert starts[0] == (float(i), 1) and starts[1][1] == 0 and i < starts[1][0] < i + 1
    assert [p.choice.winner for p in offline.plans][:1] == [1]
    assert assert_same(model, take, 12) >= 1
