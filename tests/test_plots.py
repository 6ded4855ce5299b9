"""Tests of offline.figures.run: the right PNG files, readable and not blank, for both methods' report targets, on
synthetic takes and a real one."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread

from offline.figures import common, faces, graphs, run
from offline.pipeline import Result, anticipate
from offline.take import Take

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
CHEEKS = DATA / "animface" / "AnimFace_Cheeks.npz"


def synthetic_take(units: str = "cm", seed: int = 0) -> Take:
    """Three groups of 4 points moving along x, y and z with smooth bumps of alternating sign, 2 static."""
    rng = np.random.default_rng(seed)
    t = np.arange(180, dtype=np.float64)

    def bump(centre: float, width: float) -> np.ndarray:
        return np.exp(-0.5 * ((t - centre) / width) ** 2)

    signals = [
        bump(40, 6) - bump(100, 8) + bump(150, 6),
        -bump(45, 7) + bump(105, 6) - bump(150, 7),
        bump(30, 5) - bump(90, 6) + bump(140, 8),
    ]
    base = rng.uniform(-5.0, 5.0, (14, 3))
    positions = np.repeat(base[None], t.size, axis=0)
    for g, signal in enumerate(signals):
        for k in range(4):
            positions[:, 4 * g + k, g] += (1.0 + 0.1 * k) * signal
    positions += rng.normal(0.0, 1e-3, positions.shape)
    return Take(positions, 30.0, units=units, source="synthetic")


def busy_take(bumps: int = 15, seed: int = 0) -> Take:
    """The three groups of :func:`synthetic_take` taking turns: one bump every 1.5 s, each group's signs
    alternating every other bump, so that the paper's method plans one target per bump."""
    rng = np.random.default_rng(seed)
    t = np.arange(80 + 45 * bumps, dtype=np.float64)
    positions = np.repeat(rng.uniform(-5.0, 5.0, (14, 3))[None], t.size, axis=0)
    for k in range(bumps):
        g = k % 3
        sign = 1.0 if (k // 3) % 2 == 0 else -1.0
        signal = sign * np.exp(-0.5 * ((t - 40 - 45 * k) / 6.0) ** 2)
        positions[:, 4 * g : 4 * g + 4, g] += (1.0 + 0.1 * np.arange(4)) * signal[:, None]
    positions += rng.normal(0.0, 1e-3, positions.shape)
    return Take(positions, 30.0, units="cm", source="busy")


@pytest.fixture(scope="module")
def synthetic() -> tuple[Result, Take]:
    take = synthetic_take()
    result = anticipate(take, method="paper")
    assert result.report["targets"], "the synthetic take must plan anticipation"
    return result, take


def refined_target(t: dict, lead: float = 4.0) -> dict:
    """A report target of the refined shape (R9) made by hand from a paper one: the onset ``lead`` frames
    before ``s``, the key pose at the trigger's peak, ``a`` a third of the rise."""
    onset = t["trigger"]["start"] - lead
    peak = t["trigger"]["peak"]
    return {
        "method": "refined",
        "frame": None,
        "onset": onset,
        "anticipation_end": onset + (peak - onset) / 3.0,
        "peak": peak,
        "window": [onset, peak],
        "trigger": dict(t["trigger"]),
        "participants": list(t["participants"]),
        "winner": t["trigger"]["component"],
        "source": "mirror",
        "source_frame": None,
        "alpha": 0.5,
        "bound": "rho",
        "points_moved": [0, 1, 2, 3],
    }


def with_targets(result: Result, targets: list[dict]) -> Result:
    return replace(result, report={**result.report, "targets": targets})


def expected_names(result: Result) -> set[str]:
    n = len(result.report["targets"])
    return (
        {"components.png", "graphs.png", "overview.png", "before_after.gif", "README.txt"}
        | {f"target_{i:02d}.png" for i in range(n)}
        | {f"filmstrip_{i:02d}.png" for i in run.filmstrip_targets(result)}
    )


def check_png(path: Path) -> None:
    image = imread(path)
    assert image.ndim == 3 and image.shape[0] > 100 and image.shape[1] > 100, f"{path.name}: {image.shape}"
    rgb = image[..., :3].reshape(-1, 3)
    assert np.ptp(rgb, axis=0).max() > 0.5, f"{path.name} is nearly one colour"
    packed = np.round(rgb * 255).astype(np.int64) @ np.array([1 << 16, 1 << 8, 1])
    assert np.unique(packed).size > 10, f"{path.name} has too few colours"


def check_directory(files: list[Path], directory: Path, result: Result) -> None:
    assert {p.name for p in files} == expected_names(result)
    assert len(files) == len(set(files))
    assert {p.name for p in directory.iterdir()} == expected_names(result)
    for p in files:
        assert p.parent == directory and p.is_file()
        if p.suffix == ".png":
            check_png(p)


def test_target_marks_paper() -> None:
    t = {
        "trigger": {"component": 2, "start": 10.25, "end": 40.0, "peak": 21.5},
        "window": [10.25, 40.0],
        "anticipation_end": 20.166666,
    }
    assert common.target_method(t) == "paper"
    assert common.target_marks(t) == (10.25, 20.166666, 21.5, 10.25, 40.0)
    assert not common.closed_window(t)
    assert common.target_marks({**t, "method": "paper"}) == common.target_marks(t)
    # [s, e) = [10.25, 40): frames 11 .. 39, e itself not written.
    np.testing.assert_array_equal(common.target_frames(t, 100), np.arange(11, 40))
    np.testing.assert_array_equal(common.target_frames(t, 30), np.arange(11, 30))


def test_target_marks_refined() -> None:
    t = {
        "method": "refined",
        "onset": 7.0,
        "anticipation_end": 11.5,
        "peak": 20.5,
        "window": [7.0, 20.5],
        "trigger": {"component": 1, "start": 9.75, "end": None, "peak": 24.0},
        "participants": [1, 3],
    }
    m = common.target_marks(t)
    assert m == (7.0, 11.5, 20.5, 7.0, 20.5)
    assert common.closed_window(t)
    assert (m.onset, m.anticipation_end, m.peak) == (7.0, 11.5, 20.5)  # t_i is t_p, not trigger.peak = t^
    # [o, t_p] = [7, 20.5]: frames 7 .. 20.
    np.testing.assert_array_equal(common.target_frames(t, 100), np.arange(7, 21))
    closed = {**t, "peak": 20.0, "window": [7.0, 20.0]}
    np.testing.assert_array_equal(common.target_frames(closed, 100), np.arange(7, 21))  # t_p = 20 included


def test_target_marks_refuses_an_unknown_method() -> None:
    with pytest.raises(ValueError, match="'paper' or 'refined', got 'magic'"):
        common.target_marks({"method": "magic", "window": [0.0, 1.0]})


@pytest.mark.slow
@pytest.mark.parametrize(("units", "method"), [("cm", "paper"), ("px", "refined")])
def test_write_plots_synthetic(tmp_path: Path, units: str, method: str) -> None:
    take = synthetic_take(units)
    result = anticipate(take, method=method)
    assert result.report["targets"]
    out = tmp_path / "deep" / "plots"  # created, parents too
    files = run.write_plots(result, take, out)
    check_directory(files, out, result)
    assert "targets" in (out / "README.txt").read_text()


def test_output_graphs_change_only_inside_windows(synthetic: tuple[Result, Take]) -> None:
    result, _ = synthetic
    after = graphs.output_graphs(result)
    before = result.analysis.graphs
    assert after.shape == before.shape
    inside = np.zeros(before.shape[0], dtype=bool)
    for t in result.report["targets"]:
        inside[common.target_frames(t, before.shape[0])] = True
    np.testing.assert_allclose(after[~inside], before[~inside], atol=1e-9)
    assert np.abs(after[inside] - before[inside]).max() > 1e-3


@pytest.mark.slow
def test_every_target_gets_a_figure(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    take = busy_take()
    result = anticipate(take, method="paper")
    n = len(result.report["targets"])
    assert n > 12
    monkeypatch.setattr(run, "MAX_FILMSTRIPS", 2)  # each filmstrip costs as much as a target figure
    films = run.filmstrip_targets(result)
    assert len(films) == 2 and films == sorted(films)
    files = run.write_plots(result, take, tmp_path)
    names = [p.name for p in files]
    assert names[:3] == ["components.png", "graphs.png", "overview.png"]
    assert [x for x in names if x.startswith("target_")] == [f"target_{i:02d}.png" for i in range(n)]
    assert [x for x in names if x.startswith("filmstrip_")] == [f"filmstrip_{i:02d}.png" for i in films]
    # each filmstrip right after its target's figure
    for i in films:
        assert names.index(f"filmstrip_{i:02d}.png") == names.index(f"target_{i:02d}.png") + 1
    assert names[-1] == "README.txt"
    check_png(tmp_path / "overview.png")
    check_png(tmp_path / f"target_{n - 1:02d}.png")
    readme = (tmp_path / "README.txt").read_text()
    assert f"Filmstrips for the 2 largest of {n} targets only" in readme
    assert f"{films[0]:02d}, {films[1]:02d}." in readme
    assert f"{n} targets, none skipped" in readme


def test_filmstrips_go_to_the_largest_targets(synthetic: tuple[Result, Take], monkeypatch: pytest.MonkeyPatch) -> None:
    result, _ = synthetic
    targets = result.report["targets"]
    # A copy of target 0 whose key pose sits where its trigger has not moved yet: size 0.
    still = {**targets[0], "trigger": {**targets[0]["trigger"], "peak": targets[0]["window"][0]}}
    many = with_targets(result, [still, *targets])
    monkeypatch.setattr(run, "MAX_FILMSTRIPS", len(targets))
    assert run.filmstrip_targets(many) == list(range(1, len(targets) + 1))
    monkeypatch.setattr(run, "MAX_FILMSTRIPS", 100)
    assert run.filmstrip_targets(many) == list(range(len(targets) + 1))


@pytest.mark.slow
def test_figures_of_refined_report_targets(synthetic: tuple[Result, Take], tmp_path: Path) -> None:
    result, take = synthetic
    refined = with_targets(result, [refined_target(t) for t in result.report["targets"]])
    after = graphs.output_graphs(result)
    check_png(graphs.plot_target(refined, 0, after, tmp_path / "target.png"))
    check_png(faces.plot_filmstrip(refined, 0, take, tmp_path / "film.png"))
    check_png(graphs.plot_overview(refined, after, "synthetic", tmp_path / "overview.png"))
    # A single target given by hand, not in the report.
    own = refined_target(result.report["targets"][-1], lead=2.5)
    check_png(graphs.plot_target(result, 0, after, tmp_path / "own.png", t=own))
    check_png(faces.plot_filmstrip(result, 0, take, tmp_path / "own_film.png", t=own))


@pytest.mark.slow
def test_no_targets_writes_the_overviews(synthetic: tuple[Result, Take], tmp_path: Path) -> None:
    result, take = synthetic
    files = run.write_plots(replace(with_targets(result, []), plans=[], before=[]), take, tmp_path)
    assert [p.name for p in files] == ["components.png", "graphs.png", "overview.png", "before_after.gif", "README.txt"]
    check_png(tmp_path / "overview.png")


def test_result_of_another_take_is_refused(synthetic: tuple[Result, Take], tmp_path: Path) -> None:
    result, take = synthetic
    other = Take(take.positions[:-1], take.fps, units=take.units)
    with pytest.raises(ValueError, match="shape"):
        run.write_plots(result, other, tmp_path)


def test_image_units() -> None:
    assert faces.image_units("px")
    assert faces.image_units("pixels (x,y image coords)")
    assert not faces.image_units("cm")
    assert not faces.image_units("")


@pytest.mark.slow
@pytest.mark.skipif(not CHEEKS.exists(), reason=f"no real data at {DATA}")
def test_write_plots_cheeks(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    d = np.load(CHEEKS)
    take = Take(d["positions"], float(d["fps"]), list(d["marker_names"]), str(d["units"]), source="Cheeks")
    result = anticipate(take, stabilize=("ForeHead_M", "ForeHead_L", "ForeHead_R", "NoseTop"))
    assert len(result.report["targets"]) > 0
    # Six targets and two filmstrips keep the test fast: every figure costs about 0.3 s here.
    result = with_targets(result, result.report["targets"][:6])
    monkeypatch.setattr(run, "MAX_FILMSTRIPS", 2)
    files = run.write_plots(result, take, tmp_path)
    check_directory(files, tmp_path, result)
    assert "overview.png" in (tmp_path / "README.txt").read_text()
