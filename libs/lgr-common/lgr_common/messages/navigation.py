"""Commands to the navigator (`lgr/{r}/navigator/run`): drive one episode from the current pose.

The evaluator resets the simulator, asks the navigator to find the target, then judges the
result with the simulator's ground truth; the navigator itself never sees that ground truth.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from lgr_common.messages.base import Message
from lgr_common.messages.commands import Result
from lgr_common.messages.sensing import Finite, RobotPose

StopReason = Literal["target_reached", "budget_viewpoints", "budget_distance", "no_frontier", "stuck", "error"]


class NavigateCommand(Message):
    episode_id: str
    target: Annotated[str, Field(min_length=1, max_length=100)]
    """Plain-words target ("toilet")."""
    policy: str = "lgr-fused"
    seed: int = 0
    max_viewpoints: Annotated[int, Field(ge=1)] = 40
    max_distance_m: Annotated[float, Field(gt=0)] = 200.0
    site: Annotated[str, Field(min_length=1, max_length=200, pattern=r"^[A-Za-z0-9_.:\-]+$")] | None = None
    """The site (house world frame) of the episode: MRID is asked first and fed with what the
    robot sees. None: no memory, LGR alone (the behaviour before MRID)."""


class NavigateResult(Result):
    episode_id: str = ""
    policy: str = ""
    stop_reason: StopReason = "error"
    target_seen: bool = False
    viewpoints: Annotated[int, Field(ge=0)] = 0
    path_length_m: Annotated[float, Field(ge=0)] = 0.0
    ranker_calls: Annotated[int, Field(ge=0)] = 0
    bumps: Annotated[int, Field(ge=0)] = 0
    final_pose: RobotPose | None = None
    trajectory: list[tuple[Finite, Finite]] = Field(default_factory=list)
    """Every pose the robot reached, in order (x, z)."""
    found_by: Literal["memory", "lgr"] | None = None
    """Which search the target was found by when the robot stopped at it (`target_reached`):
    `memory` when MRID's remembered place led there, `lgr` for the mapless search (whatever the
    subgoal policy); None otherwise."""
    memory_tries: Annotated[int, Field(ge=0)] = 0
    """Remembered places the robot drove to verify."""
    memory_absent: Annotated[int, Field(ge=0)] = 0
    """Of those, how many it found empty (reported to MRID as negative observations)."""
