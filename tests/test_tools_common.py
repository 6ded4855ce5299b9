"""Tests of tools.common: the options the tools share, their argument types, their JSON and a child's environment;
and that every tool runs as ``python -m tools.NAME`` from the repository root."""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys

import pytest

from tools.common import (
    ROOT,
    add_common_arguments,
    child_env,
    parse_ints,
    parse_refs,
    parse_sizes,
    tool_parser,
    write_json,
)

TOOLS = sorted(p.stem for p in (ROOT / "tools").glob("*.py") if p.stem not in ("__init__", "common"))


def test_common_options_come_in_one_order_with_the_tools_changes():
    p = tool_parser("First paragraph.\n\nThe rest.")
    add_common_arguments(p, check={"help": "exit 1 when X"}, seed=True, lookahead={"default": 18}, json=False)
    assert p.description == "First paragraph."
    assert [a.dest for a in p._actions[1:]] == ["lookahead", "seed", "check"]  # COMMON's order, not the call's
    args = p.parse_args([])
    assert (args.lookahead, args.seed, args.check) == (18, 0, False)
    assert "exit 1 when X" in p.format_help() and "L in frames (default: 18)" in p.format_help()
    assert p.parse_args(["--seed", "3", "--check"]).seed == 3


def test_a_points_default_given_as_text_is_parsed_and_shown_as_written():
    p = add_common_arguments(tool_parser(None), points={"default": "41,468"})
    assert p.parse_args([]).points == [41, 468]
    assert p.parse_args(["--points", "5023"]).points == [5023]
    assert "point counts (default: 41,468)" in p.format_help()


def test_an_unknown_common_option_is_refused_by_name():
    with pytest.raises(TypeError, match="no common option sead"):
        add_common_arguments(argparse.ArgumentParser(), sead=True)


def test_argument_types():
    assert parse_sizes("1500x41, 10000X468,") == [(1500, 41), (10000, 468)]
    with pytest.raises(argparse.ArgumentTypeError, match="at least 60 frames"):
        parse_sizes("59x41")
    assert parse_ints("41, 468") == [41, 468]
    with pytest.raises(argparse.ArgumentTypeError, match="a point count is an integer of at least 2, got '1'"):
        parse_ints("41,1")
    assert parse_refs(" A, B,,C ") == ("A", "B", "C")
    assert parse_refs(None) == parse_refs("") == ()


def test_write_json_indents_by_two_and_ends_the_line(tmp_path):
    write_json(tmp_path / "a.json", {"a": [1, 2]})
    assert (tmp_path / "a.json").read_text() == '{\n  "a": [\n    1,\n    2\n  ]\n}\n'
    with pytest.raises(ValueError):
        write_json(tmp_path / "b.json", {"a": math.nan}, allow_nan=False)


def test_child_env_puts_the_checkout_first_on_pythonpath(monkeypatch, tmp_path):
    monkeypatch.delenv("PYTHONPATH", raising=False)
    assert child_env()["PYTHONPATH"] == str(ROOT)
    monkeypatch.setenv("PYTHONPATH", "/elsewhere")
    env = child_env({"MALLOC_ARENA_MAX": "2"}, root=tmp_path)
    assert env["PYTHONPATH"] == os.pathsep.join([str(tmp_path), "/elsewhere"]) and env["MALLOC_ARENA_MAX"] == "2"


# Each tool as python -m runs it (runpy, as __main__, the root first on sys.path), in one interpreter for all.
AS_MODULES = """
import contextlib, io, runpy, sys
for name in sys.argv[1:]:
    sys.argv = [name, "--help"]
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.suppress(SystemExit):
        runpy.run_module(f"tools.{name}", run_name="__main__", alter_sys=True)
    print(name, out.getvalue().startswith("usage: "))
"""


def test_every_tool_runs_as_a_module_from_the_root():
    proc = subprocess.run(
        [sys.executable, "-c", AS_MODULES, *TOOLS], cwd=ROOT, capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == [w for name in TOOLS for w in (name, "True")], proc.stderr
