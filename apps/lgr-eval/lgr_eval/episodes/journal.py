"""The resume journal of a run: `DIR/episodes.jsonl`."""

from __future__ import annotations

import json
from pathlib import Path

from lgr_eval.episodes.tasks import EpisodeRecord, EpisodeTask


class Journal:
    """`DIR/episodes.jsonl`: every record as soon as it is known, so an interrupted run loses
    nothing and `--resume` runs only the episodes still missing."""

    def __init__(self, path: Path, resume: bool) -> None:
        self.path = path
        self.records: dict[tuple[str, str], EpisodeRecord] = {}
        if resume and path.is_file():
            for line in path.read_text().splitlines():
                if line.strip():
                    record = EpisodeRecord(**json.loads(line))
                    self.records[(record.episode, record.policy)] = record
        path.parent.mkdir(parents=True, exist_ok=True)
        if not resume:
            path.write_text("")

    def todo(self, tasks: list[EpisodeTask]) -> list[EpisodeTask]:
        return [t for t in tasks if (t.spec.episode_id, t.policy) not in self.records]

    def add(self, record: EpisodeRecord) -> None:
        self.records[(record.episode, record.policy)] = record
        with self.path.open("a") as out:
            out.write(json.dumps(record.to_json()) + "\n")
