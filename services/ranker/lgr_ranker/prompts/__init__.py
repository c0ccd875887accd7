"""Prompt templates: package data a user can read and replace (`LGR_RANKER_PROMPTS_DIR`).

`paper.toml` holds the paper's prompts word for word (the per-view room classification, then the
ranking prompt with its "Important Rules" and "Expected Output"), rendered as one multi-turn chat
(`Prompts.conversation`); `compact.toml` one prompt that asks for rooms and ranking as JSON.
Rendering is here; what the model answers is read by `lgr_ranker.parsing`.
"""

from __future__ import annotations

import hashlib
import json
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
    "rank": {"target": "x", "og": "x", "n": 2, "steps": "Step 1: bedroom", "rlc": "[bedroom]"},
}
Message = dict[str, str]
"""One chat turn: {"role": "user" | "assistant", "content": text}."""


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
    rooms_format: str = "plain"
    """How {rlc} is written: `json` (as the paper's figure) or `plain`."""

    def objects(self, objects: Sequence[str]) -> str:
        return ", ".join(objects) if objects else self.nothing

    def room_list(self, rooms: Sequence[str]) -> str:
        return json.dumps(list(rooms)) if self.rooms_format == "json" else room_list(rooms)

    def classify_prompt(self, objects: Sequence[str], rooms: Sequence[str]) -> str:
        assert self.classify is not None
        return self.classify.format(od=self.objects(objects), rlc=self.room_list(rooms))

    def conversation(self, query: Query, answers: Sequence[str]) -> list[Message]:
        """The paper's flow as one chat: each view's classification prompt and the model's
        answer, in step order, then the ranking prompt (the last user turn)."""
        messages: list[Message] = []
        for candidate, answer in zip(query.candidates, answers, strict=True):
            messages.append({"role": "user", "content": self.classify_prompt(candidate.objects, query.room_categories)})
            messages.append({"role": "assistant", "content": answer})
        messages.append({"role": "user", "content": self.rank_prompt(query, ())})
        return messages

    def rank_prompt(self, query: Query, rooms: Sequence[str] = ()) -> str:
        """The ranking prompt; `rooms` are step 1's answers (paper style), unused by compact."""
        steps = "\n".join(
            self.step.format(k=k, room=rooms[k - 1] if rooms else "", od=self.objects(c.objects))
            for k, c in enumerate(query.candidates, start=1)
        )
        return self.rank.format(target=query.target, og=query.target, n=len(query.candidates), steps=steps,
                                rlc=self.room_list(query.room_categories))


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
                              rank=data["rank"], classify=data["classify"] if style == "paper" else None,
                              rooms_format=data.get("rooms_format", "plain"))
            if prompts.rooms_format not in ("json", "plain"):
                raise KeyError(f"rooms_format must be json or plain, not {prompts.rooms_format!r}")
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
