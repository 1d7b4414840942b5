"""The paper's published numbers, held in rtdsst.report.paper_tables.

Checked two ways: against the paper's text (when ../shared is present) and against
each other (the reductions stated in the text follow from Tables 3-4).
"""

import re

import pytest

from _shared import PAPER_TEXT
from rtdsst.report import paper_tables as pt

PAPER = PAPER_TEXT


def _paper_text() -> str:
    if not PAPER.is_file():
        pytest.skip("../shared/paper not available")
    return PAPER.read_text(encoding="utf-8")


def _parse_table(text: str, caption: str) -> dict:
    """(stage, motion) -> (ES, ESS) from the tab-separated table after ``caption``."""
    block = text.split(caption, 1)[1].split("TABLE", 1)[0]
    out, stage = {}, None
    for line in block.splitlines():
        cells = [c.strip() for c in line.split("\t") if c.strip()]
        if len(cells) == 1 and cells[0].lower() in ("minor", "medium"):
            stage = cells[0].lower()
        elif len(cells) == 3 and stage and re.fullmatch(r"[\d.]+", cells[1]):
            out[(stage, cells[0])] = (float(cells[1]), float(cells[2]))
            if len(out) == 6:
                break
    return out


@pytest.mark.parametrize("caption, table", [
    ("TABLE 3: Equipment top peak accelerations.", pt.TABLE3_EQUIPMENT_TOP),
    ("TABLE 4: Structure top peak accelerations.", pt.TABLE4_STRUCTURE_TOP),
])
def test_tables_match_the_paper_text(caption, table):
    parsed = _parse_table(_paper_text(), caption)
    assert len(parsed) == 6
    assert {k: (v["ES"], v["ESS"]) for k, v in table.items()} == parsed


def test_stated_reductions_appear_in_the_text():
    text = _paper_text().replace("\n", " ")
    for values in list(pt.STATED_REDUCTIONS_PCT.values()) + [pt.RTDSST_VS_NUMERICAL_PEAK_LOWER_PCT]:
        sentence = f"{values[0]:.1f}%, {values[1]:.1f}%, and {values[2]:.1f}%"
        assert sentence in text, sentence
    red = pt.REDUCED_VS_FULL_PEAK_HIGHER_PCT
    assert f"{red['minor']}%, {red['medium']}%, and {red['major']}%" in text


@pytest.mark.parametrize("quantity, table", [
    ("equipment_top_acceleration", pt.TABLE3_EQUIPMENT_TOP),
    ("structure_top_acceleration", pt.TABLE4_STRUCTURE_TOP),
])
@pytest.mark.parametrize("stage", pt.STAGES)
def test_text_reductions_follow_from_the_tables(quantity, table, stage):
    stated = pt.STATED_REDUCTIONS_PCT[(quantity, stage)]
    for motion, value in zip(pt.MOTIONS, stated):
        row = table[(stage, motion)]
        assert 100.0 * (row["ES"] - row["ESS"]) / row["ES"] == pytest.approx(value, abs=0.06)


def test_tables_are_read_only():
    with pytest.raises(TypeError):
        pt.TABLE3_EQUIPMENT_TOP[("minor", "El Centro")]["ES"] = 0.0
