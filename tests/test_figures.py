"""The docs' figures: every value marked in README.md and docs/*.md is the one docs/figures.json records (the last
output of ``python -m tools.figures``), and every recorded figure names the command that made it. Nothing here
measures anything, so nothing depends on the machine."""

from __future__ import annotations

import json
from pathlib import Path

from tools import figures

ROOT = Path(__file__).resolve().parent.parent
RECORD = json.loads(figures.FIGURES_JSON.read_text(encoding="utf-8"))["figures"]


def test_every_marked_figure_is_the_recorded_value():
    assert figures.check(ROOT) == []


def test_the_readme_has_marked_figures():
    names = {name for name, _ in figures.marks((ROOT / "README.md").read_text(encoding="utf-8"))}
    assert {"demo_plans", "demo_weights_plans", "offline_sample_targets"} <= names


def test_every_recorded_figure_names_its_command_when_and_where():
    assert RECORD
    for name, entry in RECORD.items():
        job = figures.MAKER[name]  # a figure no job makes any more is dropped by the script
        assert entry["job"] == job.name, name
        assert entry["command"] == job.command and "python" in entry["command"], name
        assert entry["measured"] in ("run", "carried over"), name
        assert entry["when"], name
        assert entry["machine"] and entry["cpu"], name
        if entry["measured"] == "carried over":
            assert job.expensive or job.needs_data, f"{name}: a cheap figure is measured, not carried over"


def test_every_figure_a_job_makes_is_marked_somewhere():
    marked = {name for doc in figures.documents(ROOT) for name, _ in figures.marks(doc.read_text(encoding="utf-8"))}
    assert set(figures.MAKER) == marked


def test_marks_open_and_close_in_pairs():
    for doc in figures.documents(ROOT):
        text = doc.read_text(encoding="utf-8")
        assert text.count("<!-- fig:") == text.count("<!-- /fig -->") == len(figures.marks(text)), doc.name


def test_rewrite_sets_inline_and_table_values_and_keeps_the_rest():
    text = "plans <!-- fig:a -->4<!-- /fig --> of\n\n<!-- fig:t -->\n\n| x |\n|---|\n| 1 |\n\n<!-- /fig -->\nend\n"
    new = figures.rewrite(text, {"a": "8", "t": "| x |\n|---|\n| 2 |"})
    assert (
        new == "plans <!-- fig:a -->8<!-- /fig --> of\n\n<!-- fig:t -->\n\n| x |\n|---|\n| 2 |\n\n<!-- /fig -->\nend\n"
    )
    assert figures.marks(new) == [("a", "8"), ("t", "| x |\n|---|\n| 2 |")]
    assert figures.rewrite(new, dict(figures.marks(new))) == new


def test_commands_run_from_the_repository_root_with_this_interpreter():
    for job in figures.JOBS:
        for step in job.steps:
            command = step.removeprefix("cd $OUT && ")
            assert command.startswith("python -m "), step
            assert "tools/" not in command.split()[2], step  # tools run as modules: python -m tools.NAME
