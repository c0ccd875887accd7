"""Prompt templates: the paper's wording, rendering, and a user's own templates."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from lgr_ranker.prompts import load_prompts
from lgr_ranker.query import Candidate, Query

from tests.ranker.ranker_support import PAPER_ROOMS

QUERY = Query(target="toilet", room_categories=PAPER_ROOMS, style="paper",
              candidates=(Candidate("a", ("bed", "pillow")), Candidate("b", ())))


FIGURES = (Path(__file__).parent / "data" / "paper_prompt_figures.tex").read_text()
"""The three figures of the paper's §"Prompt Design", copied unchanged from lgr-paper.tex."""


def figure(label: str) -> str:
    """The text of the lstlisting of the figure labelled `label`, without the figure's indentation."""
    block = FIGURES[:FIGURES.index("\\label{" + label + "}")].rsplit("\\begin{lstlisting}", 1)[1]
    lines = block.split("\n")[1:]
    lines = lines[:next(i for i, line in enumerate(lines) if "\\end{lstlisting}" in line)]
    return "\n".join(line[4:] for line in lines)


def test_paper_classification_prompt_is_the_papers() -> None:
    paper = load_prompts()["paper"]
    assert figure("fig:prompt_category") == '{"' + paper.classify + '"}'
    assert json.loads(figure("fig:room_categories")) == list(PAPER_ROOMS)
    assert paper.classify_prompt(("bed", "pillow"), PAPER_ROOMS) == (
        'The detected objects are: bed, pillow. Which room category from ["bathroom", "bedroom", "reception room", '
        '"laundry room", "kitchen", "home office", "living room", "wall"] is most likely?')
    assert paper.classify_prompt((), PAPER_ROOMS).startswith("The detected objects are: nothing.")


def test_paper_ranking_prompt_is_the_papers_word_for_word() -> None:
    paper = load_prompts()["paper"]
    assert paper.rank.replace("{n}", "{len(responses)}") == figure("fig:ranking_prompt")
    text = paper.rank_prompt(QUERY, ("bedroom", "wall"))
    assert 'where a "toilet" (defined in step 11)' in text and "All 2 steps must be ranked from 1 to 2" in text
    assert "### Important Rules:" in text and "### Expected Output:" in text and "2. [Location from Step W]" in text


def test_paper_style_is_one_conversation_in_the_papers_order() -> None:
    paper = load_prompts()["paper"]
    turns = paper.conversation(QUERY, ["It is a bedroom.", "wall"])
    assert [t["role"] for t in turns] == ["user", "assistant", "user", "assistant", "user"]
    assert turns[0]["content"] == paper.classify_prompt(("bed", "pillow"), PAPER_ROOMS)
    assert turns[1]["content"] == "It is a bedroom." and turns[3]["content"] == "wall"
    assert turns[2]["content"].startswith("The detected objects are: nothing.")
    assert turns[4]["content"] == paper.rank_prompt(QUERY)


def test_compact_prompt_lists_the_steps() -> None:
    compact = load_prompts()["compact"].rank_prompt(QUERY)
    assert "Step 1: bed, pillow\nStep 2: nothing" in compact and '{"rooms": {"1": "<room>"' in compact


def test_a_users_templates_replace_the_packaged_ones(tmp_path: Path) -> None:
    packaged = load_prompts()
    for style in ("paper", "compact"):
        text = (Path(__file__).resolve().parents[2] / "services/ranker/lgr_ranker/prompts" / f"{style}.toml").read_text()
        (tmp_path / f"{style}.toml").write_text(text.replace("most likely", "most probable"))
    mine = load_prompts(tmp_path)
    assert "most probable" in mine["paper"].classify_prompt(("bed",), PAPER_ROOMS)
    assert mine.digest != packaged.digest  # so cached answers of the old wording are not reused


def test_a_bad_placeholder_is_named(tmp_path: Path) -> None:
    (tmp_path / "paper.toml").write_text('nothing = "x"\nstep = "{k}"\nrank = "{steps}"\nclassify = "{objects}"\n')
    (tmp_path / "compact.toml").write_text('nothing = "x"\nstep = "{k}"\nrank = "{steps}"\n')
    with pytest.raises(ValueError, match=r"paper.toml: template 'classify' has a bad placeholder.*'objects'"):
        load_prompts(tmp_path)
