"""A run's progress: the bar, the running SPL per policy, and the journal each record goes to."""

from __future__ import annotations

import sys

from tqdm import tqdm

from lgr_eval.episodes.journal import Journal
from lgr_eval.episodes.tasks import EpisodeRecord, EpisodeTask


class Progress:
    """A progress bar on stderr with the running SPL per policy; records go to the journal."""

    def __init__(self, journal: Journal, policies: list[str]) -> None:
        self.journal = journal
        self.bar = tqdm(total=0, file=sys.stderr, unit="ep", dynamic_ncols=True, desc="lgr eval")
        self.spl: dict[str, list[float]] = {p: [] for p in policies}
        self.keys: list[tuple[str, str]] = []
        self.ran = 0

    def start(self, tasks: list[EpisodeTask]) -> list[EpisodeTask]:
        """The tasks still to run (all but those the journal holds)."""
        self.keys = [(t.spec.episode_id, t.policy) for t in tasks]
        self.bar.reset(total=len(tasks))
        for key in self.keys:
            if key in self.journal.records:
                self._count(self.journal.records[key])
        return self.journal.todo(tasks)

    def records(self) -> list[EpisodeRecord]:
        """The records of this run's tasks (resumed ones included)."""
        return [self.journal.records[k] for k in self.keys if k in self.journal.records]

    def update(self, record: EpisodeRecord) -> None:
        self.journal.add(record)
        self.ran += 1
        self._count(record)

    def _count(self, record: EpisodeRecord) -> None:
        self.spl.setdefault(record.policy, []).append(record.spl)
        self.bar.set_postfix_str(" ".join(f"{p} {sum(v) / len(v):.2f}" for p, v in self.spl.items() if v))
        self.bar.update(1)

    def close(self) -> None:
        self.bar.close()
