"""`--mode inprocess` is `--mode services` on another transport: the same services' mains and the
same evaluator Backend (`ServicesRobot`), on a LoopbackBus instead of Zenoh. So the same episodes
give the same records on the loopback and on real Zenoh peers (the near-target measure aside: it
reads the loopback's delivery order, which Zenoh's threads do not promise)."""

from __future__ import annotations

import asyncio

import pytest

from lgr_common import keys
from lgr_common.bus import Bus
from lgr_common.errors import QueryTimeout, RemoteError
from lgr_common.messages import MapState, SnapshotQuery
from lgr_common.settings import LOCAL_ZENOH_OFFSETS, LgrSettings

from lgr_eval.backends.inprocess import sample_inprocess
from lgr_eval.commands.eval import parse_args, plan
from lgr_eval.episodes.plan import house_ref, make_tasks
from lgr_eval.backends.inprocess import InProcessStack
from lgr_eval.measures.near_target import FIELDS as NEAR_FIELDS
from lgr_eval.episodes.runner import run_task

from tests.conftest import HOUSES, free_port

HOUSE = HOUSES / "procthor_kitchen_living_mq8.json"


@pytest.fixture
def small(monkeypatch):
    """Small tiny-renderer views and a ranker that is not there (an OpenAI-style backend on a
    closed port, no retries: the ranker app answers 503, the mapper scores neutrally, the
    documented fallback), so no language model loads."""
    for key, value in {"LGR_SIM_RENDERER": "tiny", "LGR_SIM_MESHES": "false", "LGR_SIM_WIDTH": "64",
                       "LGR_SIM_HEIGHT": "48", "LGR_SIM_VIEWS": "4", "LGR_RANKER_BACKEND": "openai",
                       "LGR_RANKER_BASE_URL": f"http://127.0.0.1:{free_port()}", "LGR_RANKER_API_KEY": "none",
                       "LGR_RANKER_RETRIES": "0"}.items():
        monkeypatch.setenv(key, value)


def tasks(tmp_path):
    args = parse_args(["--house", str(HOUSE), "--episodes", "1", "--policies", "lgr-fused,random", "--seed", "2",
                       "--max-viewpoints", "3", "--pictures", "0", "--out", str(tmp_path)])
    return make_tasks(plan(args), asyncio.run(sample_inprocess([house_ref(HOUSE, inline=False)], 1, 2)))


async def connected(stack: InProcessStack, timeout_s: float = 60.0) -> None:
    """Until the evaluator's bus reaches the simulator's and the navigator's queryables (Zenoh
    peers need a moment to connect; the loopback answers at once)."""
    deadline = asyncio.get_running_loop().time() + timeout_s
    for key in (keys.sim("judge", "probe"), keys.navigator("run", "probe")):
        while True:
            try:
                await stack.bus.query(key, SnapshotQuery(), MapState, timeout_s=2.0)  # the wrong request: refused
            except RemoteError:
                break
            except QueryTimeout:
                assert asyncio.get_running_loop().time() < deadline, f"nobody answers on {key}"
                await asyncio.sleep(0.2)


async def drive(stack: InProcessStack, tasks) -> list[dict]:
    robot = stack.robot("eval0")
    try:
        await stack.start()
        await connected(stack)
        return [(await run_task(robot, task)).to_json() for task in tasks]
    finally:
        await robot.aclose()


def zenoh_buses():
    """Each service on a Zenoh peer of its own (its local port of a free block), the evaluator
    connected to all five, as `lgr up` and `lgr eval --mode services` are."""
    base = free_port_block()
    settings = LgrSettings(zenoh_base_port=base)

    def open_bus(service, counters) -> Bus:
        return Bus.open(settings, service=service, counters=counters)

    return open_bus


def free_port_block() -> int:
    from lgr_cli.stack import free_port_block as block

    return block(len(LOCAL_ZENOH_OFFSETS))


def test_loopback_and_zenoh_give_the_same_records(small, tmp_path) -> None:
    episodes = tasks(tmp_path)
    loopback = asyncio.run(drive(InProcessStack(), episodes))
    zenoh = asyncio.run(drive(InProcessStack(open_bus=zenoh_buses()), episodes))
    assert [r["error"] for r in loopback] == [None, None]
    assert all(r["left_near"] is not None for r in loopback)  # measured from the loopback's deliveries
    assert all(r["viewpoints"] >= 1 for r in loopback)
    skip = {"wall_s", *NEAR_FIELDS}
    assert [{k: v for k, v in r.items() if k not in skip} for r in zenoh] == \
        [{k: v for k, v in r.items() if k not in skip} for r in loopback]


def test_a_profile_becomes_the_services_settings() -> None:
    """`--profile paper` reaches the mapper and the navigator as their own settings: the configs
    they build are the default ones with the profile's fields replaced; a field no setting has
    is an error naming it."""
    import dataclasses

    from lgr_mapper.settings import CORE as MAPPER, MapperSettings
    from lgr_navigator.settings import CORE as NAVIGATOR, NavigatorSettings

    from lgr_eval.backends.inprocess import profile_settings
    from lgr_eval.bounds.variants import PROFILES

    paper = PROFILES["paper"]
    assert MapperSettings.load(**profile_settings(MAPPER, paper["mapper"])).mapper_config() == \
        dataclasses.replace(MapperSettings.load().mapper_config(), **paper["mapper"])
    assert NavigatorSettings.load(**profile_settings(NAVIGATOR, paper["navigator"])).config() == \
        dataclasses.replace(NavigatorSettings.load().config(), **paper["navigator"])
    with pytest.raises(ValueError, match="teleport"):
        profile_settings(MAPPER, {"teleport": True})
