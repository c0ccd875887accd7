"""Real renders for the detector tests: the views the simulator captures at a sampled pose."""

from __future__ import annotations

from pathlib import Path

from lgr_common.messages import HouseRef, ViewsMessage
from lgr_simulator.simulator import Simulator


def rendered_views(house: Path, robot_id: str, seed: int, episode_id: str) -> ViewsMessage:
    """The views captured at the first pose `GroundTruth.sample_poses` draws with `seed` in `house`."""
    sim = Simulator(robot_id=robot_id)
    try:
        sim.load_house(HouseRef(house_id=house.stem, path=str(house)))
        pose = sim.ground_truth.sample_poses(1, seed=seed)[0]
        return sim.views_at(pose.x, pose.z, episode_id=episode_id, viewpoint=0)
    finally:
        sim.close()
