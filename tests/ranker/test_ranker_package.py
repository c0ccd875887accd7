"""The ranker's common sense comes from its language model alone: its package never refers to
the scene-prior statistics, the simulator's data, or the ProcTHOR-derived vocabulary, and none of
its data files or string constants names an object or a target (no hand-written answer key)."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import lgr_ranker
from lgr_common.vocabulary import LABELS, TARGET_TYPES

PACKAGE = Path(lgr_ranker.__file__).resolve().parent
FORBIDDEN = ("scene-priors", "scene_priors", "housekeep", "igibson", "matterport", "mpcat40", "procthor",
             "ai2thor", "structured3d", "lgr_common.vocabulary", "lgr_common import vocabulary", "TARGET_TYPES",
             "lgr_simulator", "data/houses")
NAMES = sorted({*LABELS.values(), *(t.lower() for t in LABELS), *(t.lower() for t in TARGET_TYPES)}, key=len,
               reverse=True)
"""Every object name of the vocabulary: plain-words labels and ProcTHOR types (lower-cased)."""
NAME = re.compile(r"(?<![a-z])(" + "|".join(re.escape(n) for n in NAMES) + r")(?:s|es)?(?![a-z])", re.IGNORECASE)


def package_files() -> list[Path]:
    return sorted(p for p in PACKAGE.rglob("*") if p.is_file() and "__pycache__" not in p.parts)


def texts_of(path: Path) -> list[str]:
    """What a file can carry to a model: the whole file (data), or every string constant of a
    Python module (docstrings and f-string parts included; comments are not values)."""
    if path.suffix != ".py":
        return [path.read_text(encoding="utf-8")]
    return [node.value for node in ast.walk(ast.parse(path.read_text(encoding="utf-8")))
            if isinstance(node, ast.Constant) and isinstance(node.value, str)]


def test_the_package_refers_to_no_scene_prior_or_simulator_data() -> None:
    files = [p for p in package_files() if p.suffix in (".py", ".toml", ".txt", ".json", ".md")]
    assert any(p.name == "rooms.toml" for p in files) and any(p.name == "paper.toml" for p in files)
    offending = [f"{p.relative_to(PACKAGE)}: {word}" for p in files for word in FORBIDDEN
                 if word.lower() in p.read_text(encoding="utf-8").lower()]
    assert offending == []


def test_no_data_file_or_string_constant_names_an_object() -> None:
    """Room names (the paper's list), neutral templates and the request's own words only."""
    files = package_files()
    assert {p.suffix for p in files} >= {".py", ".toml"}
    offending = sorted({f"{p.relative_to(PACKAGE)}: {m.group(0)!r}" for p in files for text in texts_of(p)
                        for m in NAME.finditer(text)})
    assert offending == []


def test_the_scan_finds_a_name() -> None:
    """The scan itself can fail: a constant naming an object is caught, a room name is not."""
    found = [m.group(1).lower() for m in NAME.finditer("a bathroom with a Toilet, two sinks and a DiningTable")]
    assert found == ["toilet", "sink", "diningtable"]
    assert not NAME.findall("a {room}; The detected objects are: {od}. living room, wall, laundry room")
