"""Figures of a blendshape run (offline/figures/weights.py through offline.figures.run.write_plots)."""

from __future__ import annotations

import numpy as np
import pytest

import offline

pytest.importorskip("matplotlib")

from offline.figures.run import write_plots  # noqa: E402
from tests.test_regions import brows_and_jaw, weight_take  # noqa: E402


@pytest.mark.slow
@pytest.mark.parametrize("method", ["refined", "paper"])
def test_a_weight_run_draws_regions_and_channels_instead_of_faces(tmp_path, method):
    w, names = brows_and_jaw()
    take = weight_take(w, names)
    res = offline.anticipate(take, method=method)
    assert res.plans
    paths = write_plots(res, take, tmp_path)
    got = sorted(p.name for p in paths)
    assert "regions.png" in got and "components.png" not in got
    assert not any(n.startswith("filmstrip") for n in got)
    assert [n for n in got if n.startswith("channels_")] == [f"channels_{i:02d}.png" for i in range(len(res.plans))]
    for p in paths:
        if p.suffix == ".png":
            assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 5000
    assert "regions.png" in (tmp_path / "README.txt").read_text()
    assert np.isfinite(res.positions).all()
