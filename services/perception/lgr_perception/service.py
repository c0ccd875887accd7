"""The perception service: `lgr/{r}/views` in, `lgr/{r}/detections` out, for every robot.

The subscription keeps only the newest views per robot, so a detector slower than the camera
skips stale frames (`bus_dropped_stale`) instead of falling behind. Detection runs in a worker
thread so the loop keeps taking frames and sending heartbeats meanwhile. A frame whose payload
cannot be decoded is dropped, logged and counted (`perception_dropped{reason="corrupt"}`); a
detector that fails otherwise is counted too (`handler_errors`) and the next frame is served.
"""

from __future__ import annotations

import asyncio
import logging
import time

from lgr_common import keys
from lgr_common.bus import Received
from lgr_common.errors import ContractError
from lgr_common.logs import log_context
from lgr_common.messages import ViewsMessage
from lgr_common.service import ServiceContext

from lgr_perception.detector import Detector, build_detector
from lgr_perception.settings import PerceptionSettings

log = logging.getLogger(__name__)


async def main(ctx: ServiceContext[PerceptionSettings]) -> None:
    settings = ctx.settings
    config = settings.config()
    detector = build_detector(config)
    log.info("detector %s, noise %s, seed %d", detector.name, config.noise, config.seed)
    start(ctx, detector)


def start(ctx: ServiceContext, detector: Detector) -> None:
    """Serve `detector` on the views of every robot."""
    for name, text in (
        ("perception_views", "views messages detected"),
        ("perception_detections", "detections published"),
        ("perception_dropped", "views messages dropped, by reason"),
        ("perception_views_without_instances", "views that carried no instance segmentation"),
        ("perception_detect_seconds", "time to detect one views message"),
    ):
        ctx.counters.describe(name, text)
    subscription = ctx.bus.subscribe(keys.views(), ViewsMessage, latest=True)

    async def on_views(received: Received[ViewsMessage]) -> None:
        robot, views = keys.robot_of(received.key), received.message
        with log_context(robot=robot, episode=views.episode_id, viewpoint=views.viewpoint):
            started = time.perf_counter()
            try:
                detections = await asyncio.to_thread(detector.detect, views)
            except ContractError as exc:
                ctx.counters.inc("perception_dropped", reason="corrupt")
                log.warning("dropped views on %s: %s", received.key, exc)
                return
            ctx.counters.observe("perception_detect_seconds", time.perf_counter() - started)
            ctx.counters.inc("perception_views")
            ctx.counters.inc("perception_detections", sum(len(v.detections) for v in detections.views))
            missing = sum(v.instances is None for v in views.views)
            if missing:
                ctx.counters.inc("perception_views_without_instances", missing)
            ctx.bus.publish(keys.detections(robot), detections)

    ctx.spawn(subscription.serve(on_views), name="perception-views")
    ctx.status = "ok"
