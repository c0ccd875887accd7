"""Commands to the simulator (Zenoh queryables `lgr/{r}/sim/...`) and their results.

`reset`, `capture` and `move` are what any robot answers. `episodes` and `judge` are for the
evaluator only: they read the simulator's ground truth, which is never published to the mapper
or the navigator's policy.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal, get_args

from pydantic import Field, model_serializer, model_validator

from lgr_common.errors import ErrorInfo, from_info
from lgr_common.messages.base import Message, Model
from lgr_common.messages.sensing import Finite, RobotPose


class Result(Message):
    """Base of every command result: `error` is set instead of raising across the wire."""

    error: ErrorInfo | None = None

    @property
    def ok(self) -> bool:
        return self.error is None

    def raise_for_error(self) -> None:
        if self.error is not None:
            raise from_info(self.error)


class HouseRef(Model):
    """A house: inline ProcTHOR JSON (works across machines) or a path the simulator can read."""

    house_id: str
    house: dict[str, Any] | None = None
    path: str | None = None

    @model_validator(mode="after")
    def _one_source(self) -> HouseRef:
        if (self.house is None) == (self.path is None):
            raise ValueError("give exactly one of `house` (inline JSON) or `path`")
        return self


class ResetCommand(Message):
    episode_id: Annotated[str, Field(min_length=1, max_length=200)]
    house: HouseRef
    start: RobotPose
    target: str = ""
    """The target's object type, kept by the simulator for `judge`."""


class ResetResult(Result):
    episode_id: str = ""
    pose: RobotPose | None = None


class CaptureCommand(Message):
    episode_id: str
    viewpoint: Annotated[int, Field(ge=0)]


class CaptureResult(Result):
    episode_id: str = ""
    viewpoint: int = 0
    pose: RobotPose | None = None
    views: int = 0
    """How many views were published on `lgr/{r}/views`."""


class MoveCommand(Message):
    episode_id: str
    waypoints: Annotated[list[tuple[Finite, Finite]], Field(max_length=100_000)]
    """World (x, z) points, driven in order along straight segments."""
    final_yaw_deg: Finite | None = None


class MoveResult(Result):
    episode_id: str = ""
    pose: RobotPose | None = None
    bumped: bool = False
    contact_xz: tuple[Finite, Finite] | None = None
    """Where the bumper touched, when `bumped`."""
    distance_m: Annotated[float, Field(ge=0)] = 0.0
    path_length_m: Annotated[float, Field(ge=0)] = 0.0
    """Total driven since reset."""
    waypoints_reached: int = 0


StratumName = Literal["start_room", "no_decision", "decision"]
STRATA: tuple[str, ...] = get_args(StratumName)
"""Issue 32's episode strata, in order (`lgr_simulator.strata` classifies): the target in the
start room; no room with a wrong branch on the shortest way; at least one."""


def _leave_out_unset(data: dict, added: tuple[str, ...], unset: object) -> dict:
    """Fields added to a message after its first version are left out of its JSON while they hold
    their default, so a reader of the first shape (which refuses unknown fields) still reads
    what a new writer sends it unless it asked for the addition."""
    for name in added:
        if name in data and data[name] == unset:
            del data[name]
    return data


class EpisodeSpec(Model):
    """One ObjectNav episode: (house, start pose, target type), with its geodesic l*, and, when
    the query asked for them (`EpisodesQuery.strata`), its stratum (issue 32)."""

    house_id: str
    index: Annotated[int, Field(ge=0)]
    episode_id: str
    start: RobotPose
    target: str
    """Plain-words target ("toilet"), what the robot is told."""
    target_type: str
    """ProcTHOR object type ("Toilet"), what the simulator judges."""
    shortest_path_m: Annotated[float, Field(ge=0)]
    stratum: StratumName | None = None
    """Where room-level knowledge can matter on the way (`lgr_simulator.strata`): the target in
    the start room, no room with a wrong branch on the shortest path, or at least one."""
    wrong_branches: Annotated[int, Field(ge=0)] | None = None
    """(path room, off-path neighbour) pairs before the target's room (`lgr_simulator.strata`)."""

    @model_serializer(mode="wrap")
    def _serialize(self, handler):
        return _leave_out_unset(handler(self), ("stratum", "wrong_branches"), None)


class EpisodesQuery(Message):
    house: HouseRef
    count: Annotated[int, Field(ge=1, le=10_000)]
    seed: int
    targets: list[str] | None = None
    """Object types allowed as targets; None means the default target vocabulary."""
    min_geodesic_m: Annotated[float, Field(ge=0)] = 3.0
    strata: bool = False
    """Also classify each episode (`EpisodeSpec.stratum`, `wrong_branches`). Added after the
    first shape: left out of the JSON when false, so an older simulator still answers a query
    that does not ask for strata (one that asks needs a simulator that knows the field)."""

    @model_serializer(mode="wrap")
    def _serialize(self, handler):
        return _leave_out_unset(handler(self), ("strata",), False)


class EpisodesResult(Result):
    episodes: list[EpisodeSpec] = Field(default_factory=list)


class JudgeQuery(Message):
    episode_id: str


class JudgeResult(Result):
    episode_id: str = ""
    success: bool = False
    distance_to_success_m: Annotated[float, Field(ge=0)] = 0.0
    """Geodesic distance from the final pose to the success region."""
    path_length_m: Annotated[float, Field(ge=0)] = 0.0
    shortest_path_m: Annotated[float, Field(ge=0)] = 0.0
