"""Map-based search (the paper's MRID step): before searching mapless, drive to where MRID
remembers the target and look there; pure and synchronous.

The navigator asks MRID once per episode (`episode.py`); with a confident answer it holds a
`MapSearch`, which orders the remembered places (nearest first, straight-line, among those
confident enough) and tracks the one being tried:

- the subgoal is the path towards the place, cut where it comes within `memory_look_m` of it:
  the robot looks from there (close enough for the detector, far enough that a low or a wall-
  mounted object is still inside the camera's field of view); while the place is not reachable
  on the map yet, the frontier that best approaches it (the navigator's `approach`);
- the target detected (anywhere) ends the map-based search: the navigator drives to it, and the
  episode's `found_by` is `memory`;
- looked from within `memory_look_m` (+ tolerance) and not detected near the place: the place
  is *absent* (reported to MRID, a negative observation), and the next place is tried, up to
  `memory_attempts`; then LGR from where the robot stands (`found_by` `lgr` if it then finds it);
- a place that stays unreachable, or costs more than `memory_max_viewpoints`, is given up
  without a report (nothing was seen there).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from lgr_common.messages import ObjectInstance, RememberedObject

from lgr_navigator.config import NavigatorConfig


@dataclass
class MapSearch:
    config: NavigatorConfig
    places: list[RememberedObject]
    """Remembered instances of the target still to try, in order."""
    active: RememberedObject | None = None
    tries: int = 0
    viewpoints_on_place: int = 0
    absent: list[int] = field(default_factory=list)
    """Ids of the places found empty (all reported)."""
    gave_up: list[int] = field(default_factory=list)

    @classmethod
    def start(cls, config: NavigatorConfig, objects: list[RememberedObject], xz: tuple[float, float]) -> MapSearch:
        confident = [o for o in objects if o.confidence >= config.memory_min_confidence]
        confident.sort(key=lambda o: (math.dist(xz, (o.position[0], o.position[2])), -o.evidence, o.id))
        search = cls(config, confident)
        search._next()
        return search

    @property
    def searching(self) -> bool:
        return self.active is not None

    @property
    def place_xz(self) -> tuple[float, float]:
        assert self.active is not None
        return self.active.position[0], self.active.position[2]

    def as_instance(self) -> ObjectInstance:
        """The active place as an object instance (what the navigator's goal finders take)."""
        assert self.active is not None
        o = self.active
        return ObjectInstance(id=o.id, label=o.label, position=o.position, count=o.seen, score=o.confidence,
                              first_viewpoint=0, last_viewpoint=0)

    def look(self, xz: tuple[float, float], targets: list[ObjectInstance]) -> int | None:
        """After a viewpoint at `xz`: the id of the active place when the robot has now looked at
        it from close enough and the target is not there (the caller reports it), else None.
        Also counts the viewpoint against the place's budget."""
        if self.active is None:
            return None
        self.viewpoints_on_place += 1
        place = self.place_xz
        if math.dist(xz, place) > self.config.memory_look_m + self.config.goal_tolerance_m:
            if self.viewpoints_on_place > self.config.memory_max_viewpoints:
                self.give_up()
            return None
        near = self.config.success_distance_m + self.active.extent_m
        if any(math.dist((t.position[0], t.position[2]), place) <= near for t in targets):
            return None  # it is there (the navigator drives to it)
        absent = self.active.id
        self.absent.append(absent)
        self._next()
        return absent

    def give_up(self) -> None:
        """The active place cannot be reached: try the next one (no report: nothing was seen)."""
        if self.active is not None:
            self.gave_up.append(self.active.id)
        self._next()

    def stop(self) -> None:
        """The target was found: no more places."""
        self.active = None
        self.places = []

    def _next(self) -> None:
        self.active, self.viewpoints_on_place = None, 0
        if self.places and self.tries < self.config.memory_attempts:
            self.active = self.places.pop(0)
            self.tries += 1
