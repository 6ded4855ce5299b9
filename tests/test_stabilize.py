"""Independent checks of SPEC step 1: per-frame Kabsch (rotation, translation, no scale) and its inverse."""

from __future__ import annotations

import numpy as np

from offline.filtering import FilterSpec
from offline.pipeline import anticipate
from offline.stabilize import kabsch, stabilise, unstabilise
from offline.take import Take


def random_rotations(rng: np.random.Generator, count: int) -> np.ndarray:
    """(count, 3, 3) proper rotations from the QR of Gaussian matrices, sign-fixed."""
    out = np.empty((count, 3, 3))
    for t in range(count):
        q, r = np.linalg.qr(rng.normal(size=(3, 3)))
        q = q * np.sign(np.diag(r))
        if np.linalg.det(q) < 0:
            q[:, 0] = -q[:, 0]
        out[t] = q
    return out


def rotation_about_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def test_rigid_motion_is_removed_exactly():
    rng = np.random.default_rng(10)
    frames, points = 25, 12
    pose = rng.normal(size=(points, 3)) * 5.0
    ref = np.array([0, 3, 5, 7, 11])
    rot = random_rotations(rng, frames)
    shift = rng.normal(size=(frames, 3)) * 20.0
    # x[t, n] = R_t pose[n] + c_t
    x = np.einsum("tij,nj->tni", rot, pose) + shift[:, None, :]
    motion = kabsch(x[:, ref], pose[ref])
    y = stabilise(x, motion)
    np.testing.assert_allclose(y, np.broadcast_to(pose, y.shape), atol=1e-10)
    # The fitted rotation undoes R_t.
    np.testing.assert_allclose(motion.rotation, np.transpose(rot, (0, 2, 1)), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(motion.rotation), 1.0, atol=1e-12)


def test_unstabilise_inverts_stabilise_on_nonrigid_motion():
    rng = np.random.default_rng(11)
    frames, points = 30, 9
    pose = rng.normal(size=(points, 3))
    rot = random_rotations(rng, frames)
    shift = rng.normal(size=(frames, 3))
    wobble = 0.2 * rng.normal(size=(frames, points, 3))
    x = np.einsum("tij,tnj->tni", rot, pose + wobble) + shift[:, None, :]
    motion = kabsch(x[:, :4], pose[:4])
    back = unstabilise(stabilise(x, motion), motion)
    np.testing.assert_allclose(back, x, atol=1e-12)
    # Stabilising moves each frame rigidly: pairwise distances are unchanged.
    y = stabilise(x, motion)
    for t in (0, 7, 29):
        d_x = np.linalg.norm(x[t, :, None] - x[t, None, :], axis=-1)
        d_y = np.linalg.norm(y[t, :, None] - y[t, None, :], axis=-1)
        np.testing.assert_allclose(d_y, d_x, atol=1e-12)


def test_no_scale_is_fitted():
    rng = np.random.default_rng(12)
    pose = rng.normal(size=(6, 3))
    # Twice as large, not rotated: H = 2 Q^T Q is symmetric positive, so R = I and only the centroid moves.
    x = (2.0 * pose)[None]
    motion = kabsch(x, pose)
    np.testing.assert_allclose(motion.rotation[0], np.eye(3), atol=1e-12)
    y = stabilise(x, motion)
    np.testing.assert_allclose(y[0], 2.0 * pose - pose.mean(axis=0), atol=1e-12)
    # Rotated and scaled: the rotation is recovered and the size kept.
    r = rotation_about_z(0.7)
    x2 = (2.0 * pose @ r.T + np.array([1.0, -2.0, 3.0]))[None]
    m2 = kabsch(x2, pose)
    np.testing.assert_allclose(m2.rotation[0], r.T, atol=1e-12)
    y2 = stabilise(x2, m2)[0]
    np.testing.assert_allclose(y2, 2.0 * (pose - pose.mean(axis=0)) + pose.mean(axis=0), atol=1e-12)


def test_translation_only_gives_identity_rotation():
    rng = np.random.default_rng(13)
    pose = rng.normal(size=(5, 3))
    shift = rng.normal(size=(4, 3)) * 100
    x = pose[None] + shift[:, None]
    motion = kabsch(x, pose)
    np.testing.assert_allclose(motion.rotation, np.broadcast_to(np.eye(3), (4, 3, 3)), atol=1e-12)
    np.testing.assert_allclose(stabilise(x, motion), np.broadcast_to(pose, x.shape), atol=1e-11)


def test_mirror_image_still_gives_a_proper_rotation():
    rng = np.random.default_rng(14)
    pose = rng.normal(size=(7, 3))
    mirrored = pose * np.array([-1.0, 1.0, 1.0])
    motion = kabsch(mirrored[None], pose)
    np.testing.assert_allclose(np.linalg.det(motion.rotation[0]), 1.0, atol=1e-12)
    np.testing.assert_allclose(motion.rotation[0] @ motion.rotation[0].T, np.eye(3), atol=1e-12)


# ---------------------------------------------------------------------------------------------------------
# Through the pipeline: a face with head motion gives the head-moved output of the same face without it.


def bump(t: np.ndarray, centre: float, width: float) -> np.ndarray:
    x = (t - centre) / width + 0.5
    return np.where((x > 0) & (x < 1), np.sin(np.pi * x) ** 2, 0.0)


def face_take() -> tuple[np.ndarray, list[str]]:
    """Three groups moving along x, y, z with opposite-signed bumps, and four static head points."""
    rng = np.random.default_rng(15)
    frames = 200
    t = np.arange(frames, dtype=float)
    sig_a = bump(t, 40, 24) - bump(t, 100, 30) + bump(t, 160, 20)
    sig_b = -bump(t, 44, 24) + bump(t, 98, 28) - bump(t, 165, 22)
    sig_c = bump(t, 47, 18) - 0.9 * bump(t, 150, 24)
    groups = [(sig_a, 0, [1.0, 0.9, 0.8]), (sig_b, 1, [0.7, 0.66, 0.62]), (sig_c, 2, [0.5, 0.45])]
    rest, moves = [], []
    for sig, axis, amps in groups:
        for amp in amps:
            p = rng.normal(size=3) * 3.0
            d = np.zeros((frames, 3))
            d[:, axis] = amp * sig
            rest.append(p)
            moves.append(d)
    head = np.array([[8.0, 0.0, 0.0], [-8.0, 0.0, 0.0], [0.0, 9.0, 1.0], [0.0, -2.0, 7.0]])
    pose = np.concatenate([np.array(rest), head])
    disp = np.concatenate([np.stack(moves, axis=1), np.zeros((frames, 4, 3))], axis=1)
    names = [f"p{n}" for n in range(len(rest))] + ["h0", "h1", "h2", "h3"]
    return pose[None] + disp, names


def test_pipeline_stabilisation_round_trip():
    x, names = face_take()
    frames = x.shape[0]
    t = np.arange(frames)
    # Head motion, identity at frame 0 (the neutral frame), then a slow turn and drift.
    rot = np.stack([rotation_about_z(0.3 * np.sin(2 * np.pi * k / frames)) for k in t])
    tilt = np.stack([rotation_about_z(0.2 * k / frames)[[2, 0, 1]][:, [2, 0, 1]] for k in t])
    rot = np.einsum("tij,tjk->tik", tilt, rot)
    shift = np.stack([0.05 * t, np.sin(t / 17.0) - np.sin(0.0), 0.01 * t], axis=1)
    moved = np.einsum("tij,tnj->tni", rot, x) + shift[:, None, :]
    np.testing.assert_allclose(moved[0], x[0], atol=1e-12)

    none = FilterSpec(kind="none")
    plain = anticipate(Take(x, 30.0, names), filter=none)
    head = anticipate(Take(moved, 30.0, names), filter=none, stabilize=("h0", "h1", "h2", "h3"))
    assert plain.plans, "the synthetic face must plan at least one target"
    assert len(head.plans) == len(plain.plans)
    for p, q in zip(plain.plans, head.plans, strict=True):
        assert abs(p.window.start - q.window.start) < 1e-6
        assert abs(p.source.peak - q.source.peak) < 1e-6
        assert abs(p.window.alpha - q.window.alpha) < 1e-6
    expected = np.einsum("tij,tnj->tni", rot, plain.positions) + shift[:, None, :]
    np.testing.assert_allclose(head.positions, expected, atol=1e-8)
    assert head.positions.shape == moved.shape
    # Outside every window the output is the input (up to the round trip through the head transform).
    inside = np.zeros(frames, dtype=bool)
    for p in head.plans:
        inside[p.window.frames(frames)] = True
    np.testing.assert_allclose(head.positions[~inside], moved[~inside], atol=1e-9)


def test_a_marker_take_learned_without_references_suggests_its_rigid_points(caplog):
    # The face above with head motion: its four head points are the only ones whose distances to each other never
    # change, so they are the suggestion; the motion they would remove is large enough to warn about, and with
    # --stabilize given (or no head motion) nothing is said.
    import logging

    from offline.pipeline import learn
    from offline.stabilize import HEAD_MOTION, head_motion, rigid_points

    x, names = face_take()
    t = np.arange(x.shape[0])
    rot = np.stack([rotation_about_z(0.3 * np.sin(2 * np.pi * k / x.shape[0])) for k in t])
    moved = np.einsum("tij,tnj->tni", rot, x) + np.stack([0.05 * t, 0 * t, 0 * t], axis=1)[:, None, :]
    analysed = np.ones(x.shape[1], dtype=bool)
    assert sorted(names[n] for n in rigid_points(moved, analysed)) == ["h0", "h1", "h2", "h3"]
    assert head_motion(moved, rigid_points(moved, analysed)) > HEAD_MOTION
    assert head_motion(x, rigid_points(x, analysed)) < 1e-12  # the head still: nothing to remove
    none = FilterSpec(kind="none")
    with caplog.at_level(logging.WARNING, logger="offline"):
        learn(Take(moved, 30.0, names, source="moved.npz"), filter=none)
    (line,) = [r.getMessage() for r in caplog.records if "no --stabilize" in r.getMessage()]
    assert line.startswith("moved.npz: no --stabilize") and "h0" in line and "h3" in line
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="offline"):
        learn(Take(moved, 30.0, names), filter=none, stabilize=("h0", "h1", "h2", "h3"))
        learn(Take(x, 30.0, names), filter=none)
    assert not [r for r in caplog.records if "no --stabilize" in r.getMessage()]
