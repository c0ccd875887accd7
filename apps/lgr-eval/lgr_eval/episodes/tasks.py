"""What one evaluation episode is (`EpisodeTask`) and what it gives (`EpisodeRecord`, one line of
results.json), whoever runs it."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, make_dataclass
from typing import Any

from lgr_common.errors import ErrorCode, ErrorInfo
from lgr_common.messages import EpisodeSpec, HouseRef, JudgeResult, NavigateResult
from lgr_navigator.measures import MEASURES, EpisodeOutcome, measure_episode

from lgr_eval.measures import near_target  # noqa: F401  (registers its measures before EpisodeRecord is built)


@dataclass(frozen=True)
class EpisodeTask:
    spec: EpisodeSpec
    house: HouseRef
    policy: str
    seed: int
    max_viewpoints: int = 40
    max_distance_m: float = 200.0
    picture: str | None = None
    """Where to draw the final map (a PNG path), for a sample of episodes."""
    site: str | None = None
    """The MRID site the episode runs in (`--sequence` with `--memory on`); None: no memory."""
    run: str = ""
    """Tells apart two runs of one episode by one policy (a sequence's query with memory off
    after its run with memory on): part of the episode id, not of the record."""

    @property
    def episode_id(self) -> str:
        # One id per (episode, policy, run): the services key the episode's map and random draws
        # by it (a retry after a lost service keeps it, and its target feedback starts a new map).
        return f"{self.spec.episode_id}-{self.policy}{self.run}"


def _to_json(self: Any) -> dict:
    return asdict(self)


def _failed(cls: type, task: EpisodeTask, error: str) -> Any:
    """An episode that could not be run at all (a crashed worker, a bug): the measures of an
    episode that ended in an error where it started, never judged (a failure on l*)."""
    spec = task.spec
    navigate = NavigateResult(episode_id=task.episode_id, policy=task.policy, stop_reason="error",
                              error=ErrorInfo(code=ErrorCode.INTERNAL, message=error))
    return cls(house=spec.house_id, episode=spec.episode_id, policy=task.policy, target=spec.target,
               **measure_episode(EpisodeOutcome(navigate, unjudged(task), 0.0)), **episode_fields(spec))


def episode_fields(spec: EpisodeSpec) -> dict:
    """What a record copies from its episode besides the names: the stratum (issue 32)."""
    return {"stratum": spec.stratum, "wrong_branches": spec.wrong_branches}


def _record_class() -> type:
    """`EpisodeRecord`: the episode's names, then one field per registered measure
    (`lgr_navigator.measures.MEASURES`, in their order), then the episode's stratum, then the
    sequence fields. A measure
    defined in the evaluation package registers when its module is imported: import it above,
    before this runs."""
    measured = [(m.name, m.kind) if m.required else (m.name, m.kind, field(default=None)) for m in MEASURES.values()]
    strata = [("stratum", str | None, field(default=None)), ("wrong_branches", int | None, field(default=None))]
    sequence = [("query_index", int | None, field(default=None)), ("sequence", int | None, field(default=None)),
                ("memory", bool | None, field(default=None)), ("robot", str | None, field(default=None)),
                ("moved", int | None, field(default=None)), ("memory_tries", int | None, field(default=None)),
                ("site_map_cells", int | None, field(default=None))]
    record = make_dataclass("EpisodeRecord", [("house", str), ("episode", str), ("policy", str), ("target", str),
                                              *measured, *strata, *sequence],
                            frozen=True, namespace={"to_json": _to_json, "failed": classmethod(_failed)})
    record.__module__, record.__doc__ = __name__, RECORD_DOC  # pickled by name (worker processes, Ray)
    return record


RECORD_DOC = """One line of results.json: the episode (house, episode, policy, target), every registered
measure (DESIGN §7: success, SPL, ...; why it stopped; `found_by`: `memory` or `lgr`, which search
found the target), the episode's `stratum` (`start_room`, `no_decision` or `decision`) and
`wrong_branches` (`lgr_simulator.strata`; None in records written before them), and, set by
`--sequence` runs (sequences.py, None otherwise), `query_index`
(1-based position of the query in its sequence), `sequence`, `memory`, `robot`, `moved`
(objects moved since the previous query of the sequence), `memory_tries` (remembered places the
map-based search tried; 0: MRID had no confident answer) and `site_map_cells` (known cells of the
site map the episode started from; 0: an empty grid)."""
EpisodeRecord = _record_class()


def unjudged(task: EpisodeTask) -> JudgeResult:
    """The judgement of an episode never judged: the robot as far as at the start."""
    spec = task.spec
    return JudgeResult(episode_id=task.episode_id, shortest_path_m=spec.shortest_path_m,
                       distance_to_success_m=spec.shortest_path_m)
