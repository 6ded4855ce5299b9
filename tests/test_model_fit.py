"""A model applied to a take recorded otherwise (offline.model_fit.fit_to, check_fits): units, frame rate, point order.

The bundled sample (60 fps, cm, 41 named points) and a model learned on it; the other takes are the same motion
in mm, at 30 fps (every other frame), with its points in another order, without names, in pixels.
"""

from __future__ import annotations

import logging

import numpy as np
import pytest

from offline import Take, TakeError, anticipate, learn, read_take
from offline.analysis import analyse
from offline.cli import main as offline_main
from offline.model_fit import check_fits, fit_to
from offline.options import sample_path
from stream.cli import main as stream_main

REFS = ("ForeHead_M", "ForeHead_L", "ForeHead_R", "NoseTop")
PERM = np.random.default_rng(5).permutation(41)


@pytest.fixture(scope="module")
def sample():
    take = read_take(sample_path())
    model = learn(take, stabilize=REFS)
    return take, model, anticipate(take, model)


def like(take: Take, positions: np.ndarray | None = None, fps: float | None = None, names="same", units=None) -> Take:
    return Take(
        take.positions if positions is None else positions,
        take.fps if fps is None else fps,
        take.names if names == "same" else names,
        take.units if units is None else units,
        source="other.npz",
    )


def save(path, take: Take) -> str:
    arrays = {"positions": take.positions, "fps": take.fps, "units": take.units}
    if take.names is not None:
        arrays["names"] = np.array(take.names)
    np.savez(path, **arrays)
    return str(path)


def close(a: np.ndarray, b: np.ndarray) -> None:
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-9 * np.ptp(b))


# -------------------------------------------------------------------------------------- refused, naming both


def test_a_take_in_other_units_and_at_another_rate_is_refused_naming_both(sample, tmp_path, capsys):
    take, model, _ = sample
    other = like(take, take.positions[::2] * 10, fps=30.0, units="mm")
    message = (
        "other.npz: the take is at 30 fps in mm, the model at 60 fps in cm; rescaling (--rescale) converts "
        "the model to mm and resampling (--resample) brings the model to 30 fps"
    )
    for refuse in (lambda: check_fits(other, model), lambda: anticipate(other, model), lambda: analyse(other, model)):
        with pytest.raises(TakeError) as err:
            refuse()
        assert str(err.value) == message
    path = save(tmp_path / "other.npz", other)
    model_path = tmp_path / "model.npz"
    model.save(model_path)
    assert offline_main([path, "--model", str(model_path), "-o", str(tmp_path / "out.npz"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "the take is at 30 fps in mm, the model at 60 fps in cm" in err[0]
    assert (
        stream_main(["run", "--model", str(model_path), "--replay", path, "--out", str(tmp_path / "s.npz"), "--quiet"])
        == 2
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "the take is at 30 fps in mm, the model at 60 fps in cm" in err[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.npz", "other.npz"]


def test_only_the_differing_quantity_is_named(sample):
    take, model, _ = sample
    with pytest.raises(
        TakeError,
        match=r"at 60 fps in mm, the model at 60 fps in cm; rescaling \(--rescale\) "
        r"converts the model to mm$",
    ):
        check_fits(like(take, take.positions * 10, units="mm"), model)
    with pytest.raises(
        TakeError,
        match=r"at 30 fps in cm, the model at 60 fps in cm; resampling \(--resample\) "
        r"brings the model to 30 fps$",
    ):
        check_fits(like(take, take.positions[::2], fps=30.0), model)


def test_pixels_are_never_converted_to_lengths(sample):
    take, model, _ = sample
    with pytest.raises(TakeError, match="at 60 fps in px, the model at 60 fps in cm: cm cannot be converted to px"):
        fit_to(like(take, units="px"), model, rescale=True, resample=True)


def test_a_rate_within_one_percent_and_unknown_units_fit_as_they_are(sample):
    take, model, _ = sample
    for fits in (like(take, fps=59.94), like(take, fps=60.5), like(take, units="")):
        assert fit_to(fits, model) is model
        check_fits(fits, model)
    with pytest.raises(TakeError, match="at 60.7 fps"):
        check_fits(like(take, fps=60.7), model)


# ----------------------------------------------------------------------------------------- rescale, resample


def test_rescaling_converts_the_model_to_the_take_s_units(sample, tmp_path, capsys):
    take, model, base = sample
    mm = like(take, take.positions * 10, units="mm")
    fitted = fit_to(mm, model, rescale=True)
    assert fitted.units == "mm" and model.units == "cm"  # the model given is left as it was
    close(fitted.x0, model.x0 * 10)
    close(fitted.bank.displacement, model.bank.displacement * 10)
    assert fitted.a_max == pytest.approx(model.a_max * 10) and fitted.size_scale == pytest.approx(model.size_scale * 10)
    result = anticipate(mm, model, rescale=True)
    close(result.positions, base.positions * 10)
    assert [p.window.onset for p in result.plans] == [p.window.onset for p in base.plans]
    m = tmp_path / "m.npz"
    model.save(m)
    out = tmp_path / "out.npz"
    assert offline_main([save(tmp_path / "mm.npz", mm), "--model", str(m), "-o", str(out), "--quiet", "--rescale"]) == 0
    back = read_take(out)
    assert back.units == "mm"
    close(back.positions, base.positions * 10)
    assert offline_main([str(sample_path()), "--rescale", "--quiet"]) == 2
    assert "--rescale and --resample convert a model (--model)" in capsys.readouterr().err


def test_resampling_brings_the_model_to_the_take_s_rate(sample, tmp_path):
    """At 30 fps through the 60 fps model, the anticipations land where they land at 60 fps (at half the frame);
    without resampling that take was analysed with 60 fps frame counts and lost its anticipations."""
    take, model, base = sample
    half = like(take, take.positions[::2], fps=30.0)
    fitted = fit_to(half, model, resample=True)
    assert fitted.fps == 30.0 and fitted.frames == 360
    close(fitted.bank.peak, model.bank.peak / 2)
    close(fitted.bank.duration, model.bank.duration / 2)
    assert fitted.a_max == pytest.approx(model.a_max * 4)
    result = anticipate(half, model, resample=True)
    assert result.positions.shape == half.positions.shape
    onsets = [p.window.onset for p in result.plans]
    for onset in (p.window.onset for p in base.plans):
        assert min(abs(2 * o - onset) for o in onsets) <= 2.0
    m = tmp_path / "m.npz"
    model.save(m)
    assert (
        offline_main(
            [
                save(tmp_path / "half.npz", half),
                "--model",
                str(m),
                "-o",
                str(tmp_path / "o.npz"),
                "--quiet",
                "--resample",
            ]
        )
        == 0
    )
    assert read_take(tmp_path / "o.npz").fps == 30.0


# ---------------------------------------------------------------------------------------------- point order


def test_points_in_another_order_are_matched_by_name_and_the_output_keeps_the_take_s_order(sample, tmp_path, capsys):
    take, model, base = sample
    names = [take.names[i] for i in PERM]
    shuffled = like(take, take.positions[:, PERM], names=names)
    fitted = fit_to(shuffled, model)
    assert fitted.names == names
    np.testing.assert_array_equal(fitted.x0, model.x0[PERM])
    assert [fitted.names[i] for i in fitted.reference_index] == [model.names[i] for i in model.reference_index]
    assert [fitted.names[i] for i in fitted.seeds] == [model.names[i] for i in model.seeds]
    result = anticipate(shuffled, model)
    close(result.positions, base.positions[:, PERM])
    assert [t["window"] for t in result.report["targets"]] == [t["window"] for t in base.report["targets"]]
    with pytest.raises(TakeError, match="the same points in another order: fit_to"):
        check_fits(shuffled, model)  # as it is, it does not fit: the caller must use fit_to's model
    m = tmp_path / "m.npz"
    model.save(m)
    out = tmp_path / "out.csv"
    assert offline_main([save(tmp_path / "shuffled.npz", shuffled), "--model", str(m), "-o", str(out), "--quiet"]) == 0
    back = read_take(out)
    assert back.names == names
    close(back.positions, base.positions[:, PERM])


def test_other_names_are_still_refused(sample):
    take, model, _ = sample
    names = list(take.names)
    names[3] = "Elsewhere"
    with pytest.raises(TakeError, match="point 3 is 'Elsewhere' in the take but"):
        fit_to(like(take, names=names), model)


def test_a_take_without_names_is_accepted_with_a_warning(sample, caplog):
    take, model, base = sample
    unnamed = like(take, names=None)
    with caplog.at_level(logging.WARNING, logger="offline"):
        result = anticipate(unnamed, model)
    assert [r.name for r in caplog.records] == ["offline"]
    assert "other.npz: the take has no point names; its 41 points are taken in the model's order" in caplog.text
    np.testing.assert_array_equal(result.positions, base.positions)
