"""Smoke test of tools.soak: a few hundred frames through ``python -m stream run --osc-in`` on loopback."""

from __future__ import annotations

import json

import pytest

from tools import soak


def test_the_take_is_tiled_forth_and_back():
    # Forth and back without repeating the end frames: the motion stays continuous.
    assert [soak.tile_index(k, 4) for k in range(8)] == [0, 1, 2, 3, 2, 1, 0, 1]


@pytest.mark.slow
def test_fast_soak_brings_every_frame_back_in_order(tmp_path, capsys):
    out = tmp_path / "soak.json"
    assert soak.main(["--fast", "--frames", "300", "--every", "100", "--json", str(out)]) == 0
    result = json.loads(out.read_text())
    assert (result["sent"], result["received"], result["lost"]) == (300, 300, 0)
    assert result["out_of_order"] == result["duplicated"] == 0
    assert [c["frames"] for c in result["checkpoints"]] == [0, 100, 200, 300]
    assert result["latency_ms"]["n"] == 300 - result["lookahead"]
    assert "verdict: 0 lost: yes" in capsys.readouterr().out
