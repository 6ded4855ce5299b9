"""Tests of ``tools.fuzz_flood``'s pure parts: the pool of hostile datagrams (every kind in turn, the same for a seed,
under the UDP limit), the checks' arithmetic and the report. No process, no network."""

from __future__ import annotations

import io

import numpy as np

from tools import fuzz_flood as ff
from tools import fuzz_osc as fz


def _frames(count: int = 30, points: int = 6) -> tuple[np.ndarray, list[list[bytes]]]:
    positions = np.random.default_rng(4).normal(0.0, 5.0, (count, points, 3)).astype(np.float32)
    return positions, [fz.encode_frame_raw(k, k / 60, positions[k]) for k in range(count)]


def test_the_pool_has_every_kind_in_turn_the_same_for_a_seed():
    positions, frames = _frames()
    pool = ff.hostile_pool(positions, frames, 3, 2)
    assert len(pool) == 2 * len(fz.KINDS) and all(len(d) <= fz.MAX_UDP for d in pool)
    assert pool == ff.hostile_pool(positions, frames, 3, 2)
    empties = pool[fz.KIND_NAMES.index("empty_bundles")]
    assert len(empties) > 65000 and empties.count(b"#bundle\x00") > 3000


def _run(name: str, latency: list[float], keys: dict, **kw) -> ff.StreamRun:
    return ff.StreamRun(name, outputs=keys, latency_ms=latency, **kw)


def test_the_checks():
    keys = {j: (j / 60, b"x", (), ()) for j in range(10)}
    clean = _run("clean", [1.0] * 10, keys, cpu_s=0.2)
    costs = {"a": {"read": {"p50": 10.0, "p99": 20.0, "max": 400.0, "n": 5}, "unread": None}}
    good = _run("flood", [1.0] * 9 + [30.0], dict(keys), cpu_s=0.4, hostile_sent=100, counted=100)
    checks = ff.verdicts(clean, good, costs, 10, 60.0, 0.5)
    assert all(c["pass"] for c in checks.values()), checks
    late = _run("flood", [40.0] * 10, {**keys, 3: (0.0, b"y", (), ())}, hostile_sent=100, counted=99, kernel_drops=1)
    bad = ff.verdicts(clean, late, {"a": {"read": {**costs["a"]["read"], "max": 600.0}, "unread": None}}, 10, 60.0, 0.5)
    assert not any(c["pass"] for c in bad.values()), bad
    assert "9 / 10" in bad["frames"]["detail"] and "600 us" in bad["cost"]["detail"]


def test_the_report_prints_every_table():
    keys = {0: (0.0, b"x", (), ())}
    clean, flood = ff._run_json(_run("clean", [1.0], keys)), ff._run_json(_run("flood", [2.0], keys, hostile_sent=5))
    stats = {"p50": 1.0, "p99": 2.0, "max": 3.0, "n": 1}
    report = {
        "config": {"rate": 20000.0, "flood_from": "other", "fps": 60.0, "frames": 1, "lookahead": 18},
        "clean": clean,
        "flood": flood,
        "cpu_per_hostile_us": 1.5,
        "costs": {"valid_frame": {"read": stats, "unread": None}, "random_bytes": {"read": stats, "unread": stats}},
        "checks": {"frames": {"pass": True, "detail": "1 / 1"}},
    }
    out = io.StringIO()
    ff.print_report(report, out)
    text = out.getvalue()
    assert "| flood | 2.00 / 2.00 / 2.00 |" in text and "| random_bytes |" in text and "PASS: 1 / 1" in text
