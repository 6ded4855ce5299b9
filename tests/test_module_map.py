"""docs/architecture.md is what ``python -m tools.module_map`` writes for the code as it stands: one line a module,
from each module's docstring, worded for users."""

from __future__ import annotations

from pathlib import Path

from tools import module_map

ROOT = Path(__file__).resolve().parent.parent


def test_the_module_map_is_up_to_date():
    assert module_map.OUT.read_text(encoding="utf-8") == module_map.render(), (
        "docs/architecture.md is out of date: run python -m tools.module_map"
    )


def test_every_module_has_one_line():
    text = module_map.OUT.read_text(encoding="utf-8")
    for path in module_map.modules():
        rel = path.relative_to(ROOT).as_posix()
        assert text.count(f"- `{rel}`: ") == 1, rel


def test_first_sentence_of_the_first_paragraph():
    doc = "Choosing the anticipation: Eq. 1 per component (paper 4.4).\nMore here. And more.\n\nDetails."
    assert module_map.first_sentence(doc) == "Choosing the anticipation: Eq. 1 per component (paper 4.4)."


def test_internal_references_are_left_out():
    clean = module_map._clean
    assert (
        clean("Blending the anticipation (paper 4.5, SPEC step 12).")
        == "Blending the anticipation (paper 4.5, step 12)."
    )
    assert clean("The live processor (SPEC 14-16): frames in.") == "The live processor: frames in."
    assert (
        clean("Decide and blend (SPEC 9-12, 16; docs/methods.md R1-R11).")
        == "Decide and blend (docs/methods.md R1-R11)."
    )
    assert clean("OSC for engines (issue 10): floats.") == "OSC for engines: floats."
    assert clean('Blendshape takes (SPEC "Blendshape takes", B1-B2): regions.') == "Blendshape takes (B1-B2): regions."
    assert (
        clean("Settings (SPEC steps 1-12, R1-R11) with SPEC's defaults.")
        == "Settings (steps 1-12, R1-R11) with their defaults."
    )
    assert clean("Decisions at a horizon (16-17), and one plan.") == "Decisions at a horizon, and one plan."
    assert (
        clean("Figures (the paper's Figure 3, :func:`plot_graphs`).")
        == "Figures (the paper's Figure 3, `plot_graphs`)."
    )
