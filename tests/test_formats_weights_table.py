"""Tables of blendshape weights as other tools export them (offline/formats/weights_csv.py): a time or frame column
and ARKit or MediaPipe names, read as the weights they hold; anything else refused naming the layouts read."""

from __future__ import annotations

import numpy as np
import pytest

from offline.blendshapes import ARKIT_NAMES
from offline.cli import main as offline_main
from offline.errors import TakeError
from offline.formats import read_take


def weights(frames: int = 120, channels: int = 52) -> np.ndarray:
    t = np.arange(frames)[:, None]
    return np.round(np.clip(0.4 + 0.4 * np.sin(t / 9.0 + np.arange(channels)[None]), 0.0, 1.0), 4)


def write(path, header: list[str], rows: list[list[str]]) -> None:
    path.write_text("\n".join([",".join(header)] + [",".join(r) for r in rows]) + "\n")


def test_a_frame_table_with_its_rate_reads_its_weights_in_arkits_order(tmp_path):
    w = weights()
    order = list(reversed(ARKIT_NAMES))  # columns in any order
    path = tmp_path / "frames.csv"
    write(
        path,
        ["frame", *order],
        [[str(k), *(f"{w[k, ARKIT_NAMES.index(n)]:.4f}" for n in order)] for k in range(len(w))],
    )
    take = read_take(path, fps=30.0)
    assert take.names == list(ARKIT_NAMES) and take.fps == 30.0 and take.units == "weight"
    np.testing.assert_array_equal(take.positions[:, :, 0], w)
    with pytest.raises(TakeError, match="a frame column gives no rate; give the frame rate with --fps"):
        read_take(path)


def test_seconds_place_the_rows_and_a_missing_row_is_a_missing_frame(tmp_path):
    w = weights()
    kept = [k for k in range(len(w)) if k != 50]
    path = tmp_path / "seconds.csv"
    write(path, ["time_s", *ARKIT_NAMES], [[f"{k / 60:.5f}", *(f"{v:.4f}" for v in w[k])] for k in kept])
    take = read_take(path)
    assert take.fps == pytest.approx(60.0, rel=1e-9) and take.frames == len(w)
    assert np.isnan(take.positions[50, :, 0]).all()
    np.testing.assert_array_equal(take.positions[kept, :, 0], w[kept])


def test_mediapipe_categories_in_milliseconds_and_percent(tmp_path):
    # MediaPipe's face landmarker: _neutral first (no channel), no tongueOut, here written 0-100.
    names = ["_neutral", *(n for n in ARKIT_NAMES if n != "tongueOut")]
    w = weights(channels=51)
    path = tmp_path / "mediapipe.csv"
    rows = [[f"{k * 1000 / 30:.3f}", "5", *(f"{100 * v:.2f}" for v in w[k])] for k in range(len(w))]
    write(path, ["timestamp_ms", *names], rows)
    take = read_take(path)
    assert take.names == names[1:] and take.fps == pytest.approx(30.0, rel=1e-6)
    np.testing.assert_allclose(take.positions[:, :, 0], w, rtol=0, atol=1e-12)


def test_other_dialects_name_the_same_channels(tmp_path):
    w = weights(channels=3)
    path = tmp_path / "dialect.csv"
    write(
        path,
        ["time", "EyeBlinkLeft", "eyeBlink_R", "JawOpen"],
        [[f"{k / 30:.5f}", *(f"{v:.4f}" for v in w[k])] for k in range(len(w))],
    )
    take = read_take(path)
    assert take.names == ["eyeBlinkLeft", "eyeBlinkRight", "jawOpen"]


@pytest.mark.parametrize(
    ("header", "problem"),
    [
        (
            ["time", "jawOpen", "smile"],
            "column 'smile' is no blendshape name (the weights layouts read: a Live Link Face",
        ),
        (["time", "jawOpen", "JawOpen"], "channel jawOpen is in two columns"),
    ],
)
def test_a_table_that_is_no_weights_layout_is_one_line_naming_the_layouts(tmp_path, capsys, header, problem):
    path = tmp_path / "bad.csv"
    write(path, header, [["0", "0.1", "0.2"], ["0.033", "0.2", "0.3"]])
    assert offline_main(["-q", str(path)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and f"{path}: " in lines[0] and problem in lines[0], lines


def test_times_that_go_back_are_refused_naming_the_line(tmp_path):
    path = tmp_path / "back.csv"
    write(path, ["time", "jawOpen"], [["0.0", "0.1"], ["0.1", "0.2"], ["0.05", "0.3"]])
    with pytest.raises(TakeError, match="line 4: its time is not after the row before's"):
        read_take(path)


def test_a_table_goes_through_and_out_as_a_live_link_face_csv(tmp_path):
    w = weights(frames=400)
    path = tmp_path / "take.csv"
    write(path, ["time_s", *ARKIT_NAMES], [[f"{k / 30:.5f}", *(f"{v:.4f}" for v in w[k])] for k in range(len(w))])
    out = tmp_path / "out.csv"
    assert offline_main(["-q", str(path), "-o", str(out)]) == 0
    back = read_take(out)
    assert back.names == list(ARKIT_NAMES) and back.frames == len(w)
    assert back.meta["format"] == "livelink_csv"
