"""Prompt templates: package data a user can read and replace (`LGR_RANKER_PROMPTS_DIR`).

`paper.toml` holds the paper's two prompts (per-view room classification, then the ranking over
"Step 1..N"); `compact.toml` one prompt that asks for rooms and ranking as JSON. Rendering is
here; what the model answers is read by `lgr_ranker.parsing`.
"""

from __future__ import annotations

import hashlib
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from lgr_common.messages.ranking import PromptStyle

from lgr_ranker.query import Query

STYLES: tuple[PromptStyle, ...] = ("paper", "compact")
_FIELDS = {
    "classify": {"od": "x", "rlc": "[bedroom]"},
    "step": {"k": 1, "room": "bedroom", "od": "x"},
    "rank": {"target": "x", "n": 2, "steps": "Step 1: bedroom", "rlc": "[bedroom]"},
}


@dataclass(frozen=True)
class Prompts:
    """One style's templates."""

    style: PromptStyle
    system: str
    nothing: str
    step: str
    rank: str
    classify: str | None = None
    """Only the `paper` style classifies each view in its own call."""

    def objects(self, objects: Sequence[str]) -> str:
        return ", ".join(objects) if objects else self.nothing

    def classify_prompt(self, objects: Sequence[str], rooms: Sequence[str]) -> str:
        assert self.classify is not None
        return self.classify.format(od=self.objects(objects), rlc=room_list(rooms))

    def rank_prompt(self, query: Query, rooms: Sequence[str] = ()) -> str:
        """The ranking prompt; `rooms` are step 1's answers (paper style), unused by compact."""
        steps = "\n".join(
            self.step.format(k=k, room=rooms[k - 1] if rooms else "", od=self.objects(c.objects))
            for k, c in enumerate(query.candidates, start=1)
        )
        return self.rank.format(target=query.target, n=len(query.candidates), steps=steps,
                                rlc=room_list(query.room_categories))


@dataclass(frozen=True)
class PromptBook:
    styles: dict[str, Prompts]
    digest: str

    def __getitem__(self, style: str) -> Prompts:
        return self.styles[style]


def room_list(rooms: Sequence[str]) -> str:
    return "[" + ", ".join(rooms) + "]"


def load_prompts(folder: Path | None = None) -> PromptBook:
    """The templates of every style, from `folder` when given (a user's edited copies), else
    the packaged ones. A template with an unknown placeholder fails here, naming the file."""
    styles: dict[str, Prompts] = {}
    digest = hashlib.sha256()
    for style in STYLES:
        name = f"{style}.toml"
        path = folder / name if folder else None
        raw = path.read_bytes() if path else resources.files(__name__).joinpath(name).read_bytes()
        digest.update(raw)
        where = str(path or f"lgr_ranker/prompts/{name}")
        try:
            data = tomllib.loads(raw.decode("utf-8"))
            prompts = Prompts(style=style, system=data.get("system", ""), nothing=data["nothing"], step=data["step"],
                              rank=data["rank"], classify=data["classify"] if style == "paper" else None)
        except (tomllib.TOMLDecodeError, UnicodeDecodeError, KeyError) as exc:
            raise ValueError(f"{where}: not a valid prompt file: {exc!r}") from None
        for field, values in _FIELDS.items():
            template = getattr(prompts, field)
            if template is None:
                continue
            try:
                template.format(**values)
            except (KeyError, IndexError, ValueError) as exc:
                raise ValueError(f"{where}: template {field!r} has a bad placeholder: {exc!r}; "
                                 f"allowed: {sorted(values)}") from None
        styles[style] = prompts
    return PromptBook(styles=styles, digest=digest.hexdigest()[:16])
