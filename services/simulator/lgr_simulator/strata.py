"""Episode strata (issue 32): where room-level knowledge can matter on the way to a target.

Every ObjectNav episode (a start pose and a target type) falls in exactly one stratum, read off
the house's ground truth only (never the robot's observations):

- `start_room`: an instance of the target type stands in the start room (the object's centre on
  its floor); knowledge of rooms has nothing to choose;
- `no_decision`: otherwise, no room the shortest path passes before the target's room opens onto
  a room off the path: the way is forced, whatever the robot knows;
- `decision`: at least one such room, the start room included, has a *wrong branch*: a door or an
  open connection the robot fits through (`GroundTruth.room_graph`) to a room the shortest path
  does not pass.

"Rooms on the shortest path" are the rooms holding the cells of the ground-truth geodesic path
(the Dijkstra path to the type's success region that `distance_to_success` pulls taut), in
order. The last of them is the target's room: its doors are not counted, since the way ends
there. `wrong_branches` counts (path room, off-path neighbour) pairs over the rooms before it, so a
hub with three doors besides the two the path uses counts 3.

    truth = GroundTruth(parse_house(data, "h"), SimulatorConfig())
    for episode in truth.episodes("h", 50, seed=0):
        s = classify_episode(truth, episode)      # Stratum("decision", wrong_branches=3, ...)
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass

from lgr_common.messages import EpisodeSpec

# Defined once in lgr_common (the evaluator's report reads them in every mode), named here too.
from lgr_common.messages.commands import STRATA
from lgr_common.vocabulary import TARGET_GROUPS, target_group  # noqa: F401

from lgr_simulator.groundtruth import GroundTruth, resolve_type


@dataclass(frozen=True)
class Stratum:
    stratum: str
    """One of STRATA."""
    wrong_branches: int
    """(path room, off-path neighbour) pairs over the path's rooms before the target's room."""
    start_room: str
    """Id of the room of the start pose ("" when it stands on no floor)."""
    path_rooms: tuple[str, ...]
    """Room ids along the shortest path, start first, target's room last."""


@dataclass(frozen=True)
class HouseShape:
    """What a house offers room knowledge: how many rooms, and how branched its plan is."""

    rooms: int
    bedrooms: int
    bathrooms: int
    hub: str
    """Id of the room that opens onto the most rooms (the first such room on a tie)."""
    hub_type: str
    hub_degree: int
    """How many rooms the hub opens onto (`GroundTruth.room_graph`)."""


def house_shape(truth: GroundTruth) -> HouseShape:
    rooms = truth.house.rooms
    graph = truth.room_graph()
    hub = max(rooms, key=lambda r: len(graph[r.id]))  # max keeps the first of equals
    return HouseShape(len(rooms), sum(r.room_type == "Bedroom" for r in rooms),
                      sum(r.room_type == "Bathroom" for r in rooms), hub.id, hub.room_type, len(graph[hub.id]))


def classify(truth: GroundTruth, x: float, z: float, target_type: str) -> Stratum:
    """The stratum of an episode from (x, z) for a target type (a ProcTHOR type or its label);
    raises ValueError for a type the house does not hold reachably."""
    object_type = resolve_type(target_type) or target_type
    instances = truth.instances_of(object_type)
    path = tuple(truth.path_rooms(x, z, object_type))
    if not instances or not path:
        raise ValueError(f"no reachable {target_type!r} in house {truth.house.house_id}")
    start_room = truth.room_at(x, z) or path[0]
    graph = truth.room_graph()
    on_path = set(path)
    wrong = sum(len(graph.get(room, frozenset()) - on_path) for room in dict.fromkeys(path[:-1]))
    if any(i.room_id == start_room for i in instances):
        stratum = "start_room"
    elif wrong:
        stratum = "decision"
    else:
        stratum = "no_decision"
    return Stratum(stratum, wrong, start_room, path)


def classify_episode(truth: GroundTruth, episode: EpisodeSpec) -> Stratum:
    """`classify` of an episode of this house."""
    return classify(truth, episode.start.x, episode.start.z, episode.target_type or episode.target)


def with_stratum(truth: GroundTruth, episode: EpisodeSpec) -> EpisodeSpec:
    """The episode with its `stratum` and `wrong_branches` set (what `EpisodesQuery(strata=True)`
    answers: the evaluator reports SPL per stratum, in every mode)."""
    s = classify_episode(truth, episode)
    return episode.model_copy(update={"stratum": s.stratum, "wrong_branches": s.wrong_branches})


def summarize(strata: Iterable[Stratum]) -> dict[str, float]:
    """Fractions per stratum, the fraction whose target's room is next to the start room (the
    path passes exactly two rooms), and the mean wrong branches per episode; `episodes` is the
    count (0 gives zeros)."""
    items = list(strata)
    n = len(items)
    counts = Counter(s.stratum for s in items)
    out: dict[str, float] = {"episodes": float(n)}
    for name in STRATA:
        out[name] = counts[name] / n if n else 0.0
    out["next_room"] = sum(1 for s in items if s.stratum != "start_room" and len(set(s.path_rooms)) == 2) / n if n else 0.0
    out["wrong_branches"] = sum(s.wrong_branches for s in items) / n if n else 0.0
    return out
