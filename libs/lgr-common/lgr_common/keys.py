"""Zenoh key expressions: the only place where topic names are spelled (DESIGN §5).

`{r}` is a robot id. Services serve every robot: they subscribe with `ANY_ROBOT` and keep their
state per robot id, which `robot_of` reads back from a concrete key.
"""

from __future__ import annotations

from dataclasses import dataclass

ROOT = "lgr"
ANY_ROBOT = "*"
SERVICES = ("simulator", "perception", "mapper", "ranker", "navigator")


def views(robot: str = ANY_ROBOT) -> str:
    return f"{ROOT}/{robot}/views"


def pose(robot: str = ANY_ROBOT) -> str:
    return f"{ROOT}/{robot}/pose"


def detections(robot: str = ANY_ROBOT) -> str:
    return f"{ROOT}/{robot}/detections"


def map_state(robot: str = ANY_ROBOT) -> str:
    return f"{ROOT}/{robot}/map"


def sim(command: str, robot: str = ANY_ROBOT) -> str:
    """Simulator queryables: `reset`, `capture`, `move`, and for evaluation only `episodes`, `judge`."""
    if command not in SIM_COMMANDS:
        raise ValueError(f"unknown simulator command {command!r}; expected one of {SIM_COMMANDS}")
    return f"{ROOT}/{robot}/sim/{command}"


SIM_COMMANDS = ("reset", "capture", "move", "episodes", "judge")


def mapper(command: str, robot: str = ANY_ROBOT) -> str:
    """Mapper queryables: `snapshot` (full map state), `feedback` (unreachable frontiers), and
    MRID's `recall` (remembered objects of a type at a site), `absent` (a negative observation
    reported by a robot) and `qom` (the query-based occupancy map of a type at a site)."""
    if command not in MAPPER_COMMANDS:
        raise ValueError(f"unknown mapper command {command!r}; expected one of {MAPPER_COMMANDS}")
    return f"{ROOT}/{robot}/mapper/{command}"


MAPPER_COMMANDS = ("snapshot", "feedback", "recall", "absent", "qom")


def navigator(command: str, robot: str = ANY_ROBOT) -> str:
    """Navigator queryables: `run` (drive one episode, NavigateCommand -> NavigateResult)."""
    if command not in NAVIGATOR_COMMANDS:
        raise ValueError(f"unknown navigator command {command!r}; expected one of {NAVIGATOR_COMMANDS}")
    return f"{ROOT}/{robot}/navigator/{command}"


NAVIGATOR_COMMANDS = ("run",)


def health(service: str = "*", robot: str = ANY_ROBOT) -> str:
    return f"{ROOT}/{robot}/health/{service}"


def robot_of(key: str) -> str:
    """The robot id of a concrete key such as `lgr/robot0/views`."""
    parts = str(key).split("/")
    if len(parts) < 3 or parts[0] != ROOT:
        raise ValueError(f"not an LGR key: {key!r}")
    return parts[1]


def service_of_health(key: str) -> str:
    """The service name of a concrete health key such as `lgr/robot0/health/mapper`."""
    parts = str(key).split("/")
    if len(parts) != 4 or parts[2] != "health":
        raise ValueError(f"not a health key: {key!r}")
    return parts[3]


# -- who may use which key ---------------------------------------------------------------------
# The secure deployment (docker-compose.yml, `lgr router`) authenticates every process as one
# of these principals (its Zenoh user name) and lets it use exactly these keys; the router's
# access control rules are derived from this table (`lgr_common.security.access_control`).


@dataclass(frozen=True)
class Grant:
    """The key expressions one principal may use, by role."""

    publish: tuple[str, ...] = ()
    subscribe: tuple[str, ...] = ()
    query: tuple[str, ...] = ()
    """Send queries (and receive their replies)."""
    answer: tuple[str, ...] = ()
    """Declare queryables (receive queries, send replies)."""


def _health_of(*services: str) -> tuple[str, ...]:
    return tuple(health(service) for service in services)


_SEE_HEALTH = (health(),)  # every process may read heartbeats (`lgr status --here` healthchecks)

GRANTS: dict[str, Grant] = {
    # A real robot joins as the simulator: it publishes the same views and pose and answers the
    # same commands.
    "simulator": Grant(publish=(views(), pose(), *_health_of("simulator")), subscribe=_SEE_HEALTH,
                       answer=tuple(sim(command) for command in SIM_COMMANDS)),
    "perception": Grant(publish=(detections(), *_health_of("perception")), subscribe=(views(), *_SEE_HEALTH)),
    "mapper": Grant(publish=(map_state(), *_health_of("mapper")),
                    subscribe=(views(), pose(), detections(), *_SEE_HEALTH),
                    answer=tuple(mapper(command) for command in MAPPER_COMMANDS)),
    "ranker": Grant(publish=_health_of("ranker", "ranker-worker"), subscribe=_SEE_HEALTH),
    "navigator": Grant(publish=_health_of("navigator"), subscribe=(map_state(), *_SEE_HEALTH),
                       query=(sim("capture"), sim("move"), *(mapper(c) for c in MAPPER_COMMANDS)),
                       answer=(navigator("run"),)),
    # `lgr eval --mode services`: sets episodes up, asks the navigator to run them, judges them.
    "evaluator": Grant(subscribe=_SEE_HEALTH,
                       query=(sim("episodes"), sim("reset"), sim("judge"), navigator("run"), mapper("snapshot"))),
    # `lgr status` from an operator's machine: heartbeats only.
    "monitor": Grant(subscribe=_SEE_HEALTH),
}
"""Principal (Zenoh user name) -> what it may do. Anything not granted is denied."""
