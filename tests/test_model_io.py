"""Saving and loading a model (offline.model.Model.save / load): the file's permissions, a round trip, the checks
a learned model passes, the conversions to another take's order, units and rate."""

from __future__ import annotations

import os
import stat

import numpy as np
import pytest

from offline import learn, read_take
from offline.model import Model
from offline.options import sample_path

REFS = ("ForeHead_M", "ForeHead_L", "ForeHead_R", "NoseTop")


@pytest.fixture(scope="module")
def model() -> Model:
    return learn(read_take(sample_path()), stabilize=REFS)


@pytest.mark.parametrize(("umask", "mode"), [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_a_saved_model_gets_the_permissions_of_the_umask(model, tmp_path, umask, mode):
    old = os.umask(umask)
    try:
        model.save(tmp_path / "m.npz")
        model.save(tmp_path / "again.npz")
    finally:
        os.umask(old)
    assert stat.S_IMODE(os.stat(tmp_path / "m.npz").st_mode) == mode
    assert sorted(p.name for p in tmp_path.iterdir()) == ["again.npz", "m.npz"]  # no temporary file left


def test_a_model_saved_without_a_suffix_is_one_file(model, tmp_path):
    model.save(tmp_path / "MODEL")
    assert [p.name for p in tmp_path.iterdir()] == ["MODEL"]
    assert Model.load(tmp_path / "MODEL").components == model.components


def test_round_trip_keeps_every_array_and_passes_the_checks(model, tmp_path):
    model.check()
    model.save(tmp_path / "m.npz")
    back = Model.load(tmp_path / "m.npz")
    for key in (
        "x0",
        "axis",
        "magnitude",
        "label",
        "analysed",
        "strength",
        "amplitude",
        "seeds",
        "reference",
        "reference_index",
    ):
        np.testing.assert_array_equal(getattr(back, key), getattr(model, key))
    np.testing.assert_array_equal(back.bank.displacement, model.bank.displacement)
    assert (back.fps, back.names, back.units, back.frames, back.settings) == (
        model.fps,
        model.names,
        model.units,
        model.frames,
        model.settings,
    )


def test_the_bank_keeps_which_expressions_hold_and_a_file_from_before_knows_none(model, tmp_path):
    from offline.bank import BANK_KEYS

    assert model.bank.held.dtype == bool and model.bank.held.any() and not model.bank.held.all()
    model.save(tmp_path / "m.npz")
    for key in BANK_KEYS:
        np.testing.assert_array_equal(getattr(Model.load(tmp_path / "m.npz").bank, key), getattr(model.bank, key))
    with np.load(tmp_path / "m.npz") as f:
        arrays = {k: f[k] for k in f.files if k != "bank_held"}
    np.savez(tmp_path / "before.npz", **arrays)
    old = Model.load(tmp_path / "before.npz")
    assert old.bank.held.shape == model.bank.held.shape and not old.bank.held.any()


def test_a_model_file_from_before_the_held_flags_is_named_when_loaded(model, tmp_path, caplog):
    import argparse
    import logging

    from offline.options import CHOOSING, REFINED_OPTIONS, load_model

    none = argparse.Namespace(**dict.fromkeys((*CHOOSING, *REFINED_OPTIONS)))

    model.save(tmp_path / "m.npz")
    with np.load(tmp_path / "m.npz") as f:
        np.savez(tmp_path / "before.npz", **{k: f[k] for k in f.files if k != "bank_held"})
    with caplog.at_level(logging.WARNING, logger="offline"):
        load_model(str(tmp_path / "m.npz"), none)
        assert not caplog.records
        load_model(str(tmp_path / "before.npz"), none)
    named = [r.getMessage().split(" was saved before")[0] for r in caplog.records]
    assert named == [f"note: {tmp_path / 'before.npz'}"]


def test_conversions_give_models_that_pass_the_checks_and_undo_each_other(model):
    names = list(reversed(model.names))
    there = model.reordered(names).rescaled(10.0, "mm").retimed(30.0)
    there.check()
    back = there.retimed(60.0).rescaled(0.1, "cm").reordered(model.names)
    back.check()
    for key in ("x0", "magnitude", "amplitude", "strength", "reference"):
        np.testing.assert_allclose(getattr(back, key), getattr(model, key), rtol=1e-12)
    np.testing.assert_array_equal(back.label, model.label)
    np.testing.assert_array_equal(back.seeds, model.seeds)
    np.testing.assert_array_equal(back.reference_index, model.reference_index)
    np.testing.assert_allclose(back.bank.displacement, model.bank.displacement, rtol=1e-12)
    np.testing.assert_allclose(back.bank.peak, model.bank.peak, rtol=1e-12)
    assert back.a_max == pytest.approx(model.a_max, rel=1e-12)
    assert (back.units, back.fps, back.names, back.frames) == (model.units, model.fps, model.names, model.frames)


def test_a_one_euro_model_keeps_its_filter_and_the_calibration_scale(tmp_path):
    from offline.filtering import FilterSpec
    from stream.weight_demo import weight_sample_path

    take = read_take(weight_sample_path())
    model = learn(take, filter=FilterSpec("oneeuro", min_cutoff=4.0, beta=12.0))
    spec = model.settings.filter
    # The scale is the take's largest peak-to-peak of any coordinate (its gaps are filled between their ends,
    # inside the range of the known values), computed here over the known values.
    x = take.positions.reshape(take.frames, -1)
    assert spec.scale == pytest.approx(float(np.nanmax(np.nanmax(x, axis=0) - np.nanmin(x, axis=0))))
    model.save(tmp_path / "m.npz")
    back = Model.load(tmp_path / "m.npz").settings.filter
    assert (back.kind, back.min_cutoff, back.beta, back.d_cutoff, back.scale) == ("oneeuro", 4.0, 12.0, 1.0, spec.scale)


def test_settings_saved_before_the_knee_and_the_live_hold_decide_without_them():
    from offline.settings import Settings

    d = Settings().to_json()
    del d["refined"]["knee_ratio"], d["refined"]["live_hold_s"], d["refined"]["confirm_share"]
    d["refined"]["hold_s"] = 0.6
    old = Settings.from_json(d).refined
    assert old.knee_ratio == 0.0 and old.live_hold_s == 0.6 and old.confirm_share == 1.0
    assert Settings.from_json(Settings().to_json()) == Settings()
