"""The README and docs/ as a newcomer meets them: the two commands first, no working notes, links that lead
somewhere, a picture that exists."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
DOCS = [README, *sorted((ROOT / "docs").glob("*.md"))]
COMMANDS = [
    "python3 -m venv .venv && .venv/bin/pip install -q '.[all]' && .venv/bin/python -m stream",
    "python3 -m venv .venv && .venv/bin/pip install -q '.[test]' && .venv/bin/python -m pytest -q",
]


def test_readme_opens_with_its_title_then_the_two_commands():
    lines = README.read_text(encoding="utf-8").splitlines()
    assert lines[0].startswith("# ")
    fence = lines.index("```")
    assert all(not line.startswith(("#", "|", "-", "```")) for line in lines[1:fence])  # the title, a sentence
    end = lines.index("```", fence + 1)
    assert lines[fence + 1 : end] == COMMANDS  # .ci/run runs the second line


def test_readme_reads_in_five_minutes():
    assert len(README.read_text(encoding="utf-8").splitlines()) <= 150


def test_no_working_notes():
    for doc in DOCS:
        text = doc.read_text(encoding="utf-8")
        assert not re.search(r"\bSPEC\b", text), doc.name
        assert not re.search(r"\bissues? #?\d", text, re.I), doc.name
        assert "this session" not in text.lower() and "re-measured" not in text, doc.name


def _slug(heading: str) -> str:
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower().replace("`", ""))
    return text.replace(" ", "-")


def test_links_lead_to_files_and_headings_that_exist():
    for doc in DOCS:
        for target in re.findall(r"\]\(([^)\s]+)\)", doc.read_text(encoding="utf-8")):
            if re.match(r"[a-z]+://", target):
                continue
            path, _, anchor = target.partition("#")
            dest = (doc.parent / path).resolve() if path else doc
            assert dest.exists(), f"{doc.name}: {target}"
            if anchor and dest.suffix == ".md":
                headings = re.findall(r"^#+ (.+)$", dest.read_text(encoding="utf-8"), re.M)
                assert anchor in {_slug(h) for h in headings}, f"{doc.name}: {target}"


def test_the_picture_is_small_and_there():
    images = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", README.read_text(encoding="utf-8"))
    assert images
    for image in images:
        assert (ROOT / image).stat().st_size < 150_000, image
