"""Map-based search (the paper's MRID step): before searching mapless, drive to where MRID
remembers the target and look there; pure and synchronous.

The navigator asks MRID once per episode (`episode.py`); with a confident answer it holds a
`MapSearch`, which orders the remembered places (nearest first, straight-line, among those
confident enough) and tracks the one being tried:

- the subgoal is a *lookout* of the place: the reachable cell nearest the robot between
  `memory_look_min_m` and `memory_look_m` from the place from which the place is in sight on the
  map (`in_sight`; with the site's map most of the house is known at the start); while there is
  none, the point `memory_look_m` from the place towards the camera that last
  saw it (the side it was visible from: through a wall it would not be; close enough for the
  detector, far enough that a low or a wall-mounted object is inside the camera's field of
  view), the nearest reachable cell within `LOOKOUT_RADIUS_M` of that point; while none is
  reachable on the map yet, the frontier that best approaches it (the navigator's `approach`);
- the target detected ends the map-based search: the navigator drives to it, and the episode's
  `found_by` is `memory`; while a place is still to be looked at, a detection elsewhere seen only
  once (a confusion, a false positive) waits until the place is found empty, and among
  detections those near a remembered place come first (`supports`);
- looked from the lookout, the place in sight on the map (`in_sight`: no wall between, the
  views reached it), and not detected near the place: the place
  is *absent* after `memory_looks` such looks (the detector misses now and then; a second look
  from the same spot costs no path length) — reported to MRID, a negative observation — and
  the next place is tried, up to
  `memory_attempts`; then LGR from where the robot stands (`found_by` `lgr` if it then finds it);
- a place that stays unreachable, costs more than `memory_max_viewpoints`, or is not in sight
  from its lookout, is given up without a report (nothing was seen there).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from lgr_common.geometry import GridFrame
from lgr_common.messages import CellState, ObjectInstance, RememberedObject

from lgr_navigator.config import NavigatorConfig


def in_sight(grid: np.ndarray, frame: GridFrame, eye: tuple[float, float], place: tuple[float, float],
             short_m: float) -> bool:
    """Whether the straight line from `eye` to `place`, less its last `short_m` (the object
    itself and what it stands on), crosses only free cells of the map: an occupied cell (a wall)
    hides the place, an unknown one means the views did not reach it."""
    length = math.dist(eye, place)
    reach = length - short_m
    if reach <= 0:
        return True
    steps = max(int(reach / (frame.resolution / 2)), 1)
    t = np.linspace(0.0, reach / length, steps + 1)
    rows, cols = frame.to_cell(eye[0] + t * (place[0] - eye[0]), eye[1] + t * (place[1] - eye[1]))
    inside = (rows >= 0) & (rows < frame.rows) & (cols >= 0) & (cols < frame.cols)
    if not inside.all():
        return False
    return bool((grid[rows, cols] == CellState.FREE).all())


def in_sight_from(grid: np.ndarray, frame: GridFrame, eyes: np.ndarray, place: tuple[float, float],
                  short_m: float) -> np.ndarray:
    """`in_sight` for many eyes ((N, 2) world x, z) at once: a boolean per eye."""
    if len(eyes) == 0:
        return np.zeros(0, dtype=bool)
    offset = np.asarray(place, dtype=np.float64)[None, :] - eyes
    length = np.hypot(offset[:, 0], offset[:, 1])
    reach = length - short_m
    steps = max(int(reach.max() / (frame.resolution / 2)), 1)
    t = np.linspace(0.0, 1.0, steps + 1)[None, :] * (np.maximum(reach, 0.0) / np.maximum(length, 1e-9))[:, None]
    rows, cols = frame.to_cell(eyes[:, :1] + t * offset[:, :1], eyes[:, 1:] + t * offset[:, 1:])
    inside = (rows >= 0) & (rows < frame.rows) & (cols >= 0) & (cols < frame.cols)
    free = np.zeros(rows.shape, dtype=bool)
    free[inside] = grid[rows[inside], cols[inside]] == CellState.FREE
    return free.all(axis=1)


LOOKOUT_RADIUS_M = 0.5
"""The robot looks from a reachable cell this close to the lookout point."""


@dataclass
class MapSearch:
    config: NavigatorConfig
    places: list[RememberedObject]
    """Remembered instances of the target still to try, in order."""
    active: RememberedObject | None = None
    tries: int = 0
    viewpoints_on_place: int = 0
    failed_looks: int = 0
    """Looks at the active place (in range, in sight) that did not detect the target."""
    look_again: bool = False
    """The last look failed but is not the last one: capture again from where the robot stands."""
    absent: list[int] = field(default_factory=list)
    """Ids of the places found empty (all reported)."""
    gave_up: list[int] = field(default_factory=list)
    remembered: list[RememberedObject] = field(default_factory=list)
    """Every confident place at the start (what `supports` compares detections with)."""
    sighted: tuple[float, float] | None = None
    """A lookout chosen on the map (`ReachMap.nearest_in_sight`: a reachable cell from which
    the place is in sight), used instead of the camera-side point while set."""

    @classmethod
    def start(cls, config: NavigatorConfig, objects: list[RememberedObject], xz: tuple[float, float]) -> MapSearch:
        confident = [o for o in objects if o.confidence >= config.memory_min_confidence]
        confident.sort(key=lambda o: (math.dist(xz, (o.position[0], o.position[2])), -o.evidence, o.id))
        search = cls(config, list(confident), remembered=list(confident))
        search._next()
        return search

    @property
    def searching(self) -> bool:
        return self.active is not None

    @property
    def place_xz(self) -> tuple[float, float]:
        assert self.active is not None
        return self.active.position[0], self.active.position[2]

    @property
    def lookout_xz(self) -> tuple[float, float]:
        """Where to look at the active place from: `memory_look_m` from it towards the camera
        that last saw it there (that side had it in view; through a wall, the other would not)."""
        assert self.active is not None
        if self.sighted is not None:
            return self.sighted
        place = self.place_xz
        if not self.active.views:
            return place
        camera = self.active.views[-1].camera_xz
        distance = math.dist(place, camera)
        if distance < 1e-6:
            return place
        t = min(self.config.memory_look_m, distance) / distance
        return place[0] + t * (camera[0] - place[0]), place[1] + t * (camera[1] - place[1])

    def look(self, xz: tuple[float, float], targets: list[ObjectInstance], in_sight: bool) -> int | None:
        """After a viewpoint at `xz`: the id of the active place when the robot has now looked at
        it — from close enough, with the place `in_sight` (nothing mapped between) — and the
        target is not there (the caller reports it), else None. Also counts the viewpoint
        against the place's budget."""
        self.look_again = False
        if self.active is None:
            return None
        self.viewpoints_on_place += 1
        place = self.place_xz
        at_lookout = math.dist(xz, self.lookout_xz) <= LOOKOUT_RADIUS_M + self.config.goal_tolerance_m
        if at_lookout and not in_sight:
            self.give_up()  # the place cannot be seen from its lookout (something in between): no report
            return None
        if not at_lookout:
            if self.viewpoints_on_place > self.config.memory_max_viewpoints:
                self.give_up()
            return None
        near = self.config.success_distance_m + self.active.extent_m
        if any(math.dist((t.position[0], t.position[2]), place) <= near for t in targets):
            return None  # it is there (the navigator drives to it)
        self.failed_looks += 1
        if self.failed_looks < self.config.memory_looks:
            # The detector misses what it sees now and then: look once more before believing
            # the place is empty (turning in place costs no path length).
            self.look_again = True
            return None
        absent = self.active.id
        self.absent.append(absent)
        self._next()
        return absent

    def supports(self, detections: list[ObjectInstance]) -> list[ObjectInstance]:
        """The detections that agree with a remembered place not found empty (within the success
        distance plus its extent): the memory's evidence on top of the episode's, which the
        navigator prefers over a lone detection elsewhere (a confusion, a false positive)."""
        places = [p for p in self.remembered if p.id not in self.absent]
        return [d for d in detections
                if any(math.dist((d.position[0], d.position[2]), (p.position[0], p.position[2]))
                       <= self.config.success_distance_m + p.extent_m for p in places)]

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
        self.active, self.viewpoints_on_place, self.failed_looks, self.sighted = None, 0, 0, None
        if self.places and self.tries < self.config.memory_attempts:
            self.active = self.places.pop(0)
            self.tries += 1
