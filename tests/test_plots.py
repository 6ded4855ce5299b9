"""Tests of offline.plots: the right PNG files, readable and not blank, on a synthetic and a real take."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread

import offline.plots as plots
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


@pytest.fixture(scope="module")
def synthetic() -> tuple[Result, Take]:
    take = synthetic_take()
    result = anticipate(take)
    assert result.plans, "the synthetic take must plan anticipation"
    return result, take


def expected_names(plans: int) -> set[str]:
    n = min(plans, plots.MAX_TARGETS)
    return (
        {"components.png", "graphs.png", "README.txt"}
        | {f"target_{i:02d}.png" for i in range(n)}
        | {f"filmstrip_{i:02d}.png" for i in range(n)}
    )


def check_png(path: Path) -> None:
    image = imread(path)
    assert image.ndim == 3 and image.shape[0] > 100 and image.shape[1] > 100, f"{path.name}: {image.shape}"
    rgb = image[..., :3].reshape(-1, 3)
    assert np.ptp(rgb, axis=0).max() > 0.5, f"{path.name} is nearly one colour"
    packed = np.round(rgb * 255).astype(np.int64) @ np.array([1 << 16, 1 << 8, 1])
    assert np.unique(packed).size > 10, f"{path.name} has too few colours"


def check_directory(files: list[Path], directory: Path, plans: int) -> None:
    assert {p.name for p in files} == expected_names(plans)
    assert len(files) == len(set(files))
    assert {p.name for p in directory.iterdir()} == expected_names(plans)
    for p in files:
        assert p.parent == directory and p.is_file()
        if p.suffix == ".png":
            check_png(p)


@pytest.mark.parametrize("units", ["cm", "px"])
def test_write_plots_synthetic(tmp_path: Path, units: str) -> None:
    take = synthetic_take(units)
    result = anticipate(take)
    assert result.plans
    out = tmp_path / "deep" / "plots"  # created, parents too
    files = plots.write_plots(result, take, out)
    check_directory(files, out, len(result.plans))
    assert "targets" in (out / "README.txt").read_text()


def test_output_graphs_change_only_inside_windows(synthetic: tuple[Result, Take]) -> None:
    result, _ = synthetic
    after = plots.output_graphs(result)
    before = result.analysis.graphs
    assert after.shape == before.shape
    inside = np.zeros(before.shape[0], dtype=bool)
    for plan in result.plans:
        inside[plan.window.frames(before.shape[0])] = True
    np.testing.assert_allclose(after[~inside], before[~inside], atol=1e-9)
    assert np.abs(after[inside] - before[inside]).max() > 1e-3


def test_targets_are_capped_in_order(synthetic: tuple[Result, Take], tmp_path: Path,
                                     monkeypatch: pytest.MonkeyPatch) -> None:
    result, take = synthetic
    monkeypatch.setattr(plots, "MAX_TARGETS", 2)
    many = replace(result, plans=result.plans * 2, before=[result.before[i] for i in range(len(result.plans))] * 2)
    files = plots.write_plots(many, take, tmp_path)
    assert [p.name for p in files] == [
        "components.png", "graphs.png", "target_00.png", "filmstrip_00.png",
        "target_01.png", "filmstrip_01.png", "README.txt",
    ]
    assert f"first 2 of {len(many.plans)} targets" in (tmp_path / "README.txt").read_text()


def test_no_plans_writes_the_two_overviews(synthetic: tuple[Result, Take], tmp_path: Path) -> None:
    result, take = synthetic
    files = plots.write_plots(replace(result, plans=[], before=[]), take, tmp_path)
    assert [p.name for p in files] == ["components.png", "graphs.png", "README.txt"]


def test_result_of_another_take_is_refused(synthetic: tuple[Result, Take], tmp_path: Path) -> None:
    result, take = synthetic
    other = Take(take.positions[:-1], take.fps, units=take.units)
    with pytest.raises(ValueError, match="shape"):
        plots.write_plots(result, other, tmp_path)


def test_image_units() -> None:
    assert plots.image_units("px")
    assert plots.image_units("pixels (x,y image coords)")
    assert not plots.image_units("cm")
    assert not plots.image_units("")


@pytest.mark.skipif(not CHEEKS.exists(), reason=f"no real data at {DATA}")
def test_write_plots_cheeks(tmp_path: Path) -> None:
    d = np.load(CHEEKS)
    take = Take(d["positions"], float(d["fps"]), list(d["marker_names"]), str(d["units"]), source="Cheeks")
    result = anticipate(take, stabilize=("ForeHead_M", "ForeHead_L", "ForeHead_R", "NoseTop"))
    assert len(result.plans) > 0
    files = plots.write_plots(result, take, tmp_path)
    check_directory(files, tmp_path, len(result.plans))
    if len(result.plans) > plots.MAX_TARGETS:
        assert "first 12" in (tmp_path / "README.txt").read_text()
