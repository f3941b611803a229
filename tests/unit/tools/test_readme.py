"""Generated README sections are rewritten in place, and only between their markers."""

from __future__ import annotations

from pathlib import Path

import pytest

from himm_services.tools.readme import SectionMissing, markdown_table, replace_section

REPO = Path(__file__).resolve().parents[3]


def test_replace_section_keeps_everything_else(tmp_path: Path) -> None:
    readme = tmp_path / "README.md"
    readme.write_text("intro\n<!-- himm:x -->\nold\n<!-- /himm:x -->\noutro\n")
    replace_section(readme, "x", markdown_table(["a", "b"], [[1, 2]]))
    assert (
        readme.read_text()
        == "intro\n<!-- himm:x -->\n| a | b |\n|---|---|\n| 1 | 2 |\n<!-- /himm:x -->\noutro\n"
    )
    with pytest.raises(SectionMissing):
        replace_section(readme, "y", "z")


def test_the_readme_has_its_generated_sections_filled() -> None:
    text = (REPO / "README.md").read_text()
    assert "<!-- himm:bench-mapper -->\n| HIMM mapper" in text
    assert "<!-- himm:eval-nav -->\n| planner" in text
    assert "<!-- himm:eval-maps -->\n| mode | mapper" in text
    assert "<!-- himm:bench-stack -->\n| bus | robots" in text
    assert "<!-- himm:eval-person -->\n| planner | thresholds" in text
    assert "<!-- himm:bench-archive -->\n| request" in text
    assert "<!-- himm:chaos -->\n| fault | injected" in text


def test_ci_runs_exactly_the_readme_test_command() -> None:
    text = (REPO / "README.md").read_text()
    ci = (REPO / ".ci" / "run").read_text()
    assert "./run-tests             # the whole test suite" in text
    assert ci.rstrip().splitlines()[-1] == "./run-tests"
