"""What the robot believes about its target: which detected instances it takes for the target,
which of them are confirmed, and the verification of the others (detectors have false positives).

A target detected fewer than `target_min_detections` times is looked at again from each of
`verify_distances_m` in turn (a `verify` viewpoint on the way to it); seen again, it is confirmed;
missed from every one, it is dismissed as a false detection.
"""

from __future__ import annotations

import logging
import math

from lgr_common.messages import FoundBy, ObjectInstance

from lgr_navigator.config import NavigatorConfig
from lgr_navigator.vocabulary import XZ

log = logging.getLogger(__name__)


def is_target(instance: ObjectInstance, target: str) -> bool:
    return instance.label.strip().lower() == target.strip().lower()


def xz_of(instance: ObjectInstance) -> XZ:
    return instance.position[0], instance.position[2]


class TargetBelief:
    def __init__(self, config: NavigatorConfig, target: str) -> None:
        self.config, self.target = config, target
        self.seen = False
        """Whether any instance was ever taken for the target."""
        self.found_by: FoundBy | None = None
        """Which search was running when the target was first confirmed."""
        self.dismissed: list[XZ] = []
        """Where detections of the target turned out false (not seen again from nearby)."""
        self._verifying: XZ | None = None
        self._failed_looks: list[tuple[XZ, int]] = []
        """Unconfirmed targets and how many looks at them found nothing."""

    # -- changes ------------------------------------------------------------------------------
    def observe(self, objects: list[ObjectInstance]) -> list[ObjectInstance]:
        """After a viewpoint: settle the verification it was for, then return the instances
        taken for the target (detected as it, not dismissed)."""
        detected = [o for o in objects if is_target(o, self.target)]
        self._settle_verification(detected)
        targets = [o for o in detected if not self.is_dismissed(o)]
        if targets:
            self.seen = True
        return targets

    def verify_at(self, xz: XZ) -> None:
        """The next viewpoint is a verification look at the unconfirmed target at `xz`."""
        self._verifying = xz

    def confirm(self, by: FoundBy) -> None:
        if self.found_by is None:
            self.found_by = by

    def _settle_verification(self, detected: list[ObjectInstance]) -> None:
        """A target not detected again from a verification viewpoint has failed one more look;
        after the last, it is dismissed."""
        if self._verifying is None:
            return
        looked_at, self._verifying = self._verifying, None
        near = self.config.success_distance_m
        if any(math.dist(xz_of(o), looked_at) < near for o in self.confirmed(detected)):
            return
        failed = self.looks_failed(looked_at) + 1
        self._failed_looks.append((looked_at, failed))
        if failed >= len(self.config.verify_distances_m):
            log.info("target at (%.2f, %.2f) not seen again from nearby: dismissed", *looked_at)
            self.dismissed.extend(xz_of(o) for o in detected if math.dist(xz_of(o), looked_at) < near)

    # -- questions (no change) ------------------------------------------------------------------
    def confirmed(self, targets: list[ObjectInstance]) -> list[ObjectInstance]:
        return [o for o in targets if o.count >= self.config.target_min_detections]

    def is_dismissed(self, instance: ObjectInstance) -> bool:
        return any(math.dist(xz_of(instance), xz) < self.config.goal_tolerance_m for xz in self.dismissed)

    def looks_failed(self, xz: XZ) -> int:
        near = self.config.success_distance_m
        return max((n for where, n in self._failed_looks if math.dist(where, xz) < near), default=0)

    def verify_distance_m(self, instance: ObjectInstance) -> float:
        """How far from `instance` its next verification look is taken."""
        return self.config.verify_distances_m[self.looks_failed(xz_of(instance))]
