"""The bus over both transports: real Zenoh peers on loopback ports, and the in-memory
LoopbackBus. Every case runs on each, so framing, validation and counting are the same path."""

import asyncio

import pytest

from lgr_common import keys, wire
from lgr_common.bus import Bus, Loopback, LoopbackBus
from lgr_common.errors import EpisodeError, ErrorCode, QueryTimeout, RemoteError
from lgr_common.messages import CaptureCommand, CaptureResult, PoseMessage, RobotPose


def pose(x: float, robot: str = "r1") -> PoseMessage:
    return PoseMessage(robot_id=robot, episode_id="e", pose=RobotPose(x=x, z=0.0))


@pytest.fixture(params=["zenoh", "loopback"])
async def pair(request, mesh):
    if request.param == "zenoh":
        a = Bus.open(mesh.settings("a", members=("b",)))
        b = Bus.open(mesh.settings("b"))
    else:
        network = Loopback()
        a, b = LoopbackBus(network), LoopbackBus(network)
    yield a, b
    a.close()
    b.close()


async def until(predicate, timeout=5.0):
    deadline = asyncio.get_running_loop().time() + timeout
    while not predicate():
        if asyncio.get_running_loop().time() > deadline:
            raise AssertionError("condition not met in time")
        await asyncio.sleep(0.02)


async def connected(publisher: Bus, subscription, key: str, message) -> None:
    """Publish until the subscription sees a first message (peers need a moment to connect)."""
    async def first():
        while True:
            publisher.publish(key, message)
            try:
                return await asyncio.wait_for(subscription.get(), 0.2)
            except asyncio.TimeoutError:
                continue
    await asyncio.wait_for(first(), 10)


async def test_publish_subscribe_validates_and_counts(pair):
    a, b = pair
    sub = b.subscribe(keys.pose(), PoseMessage, latest=False)
    await connected(a, sub, keys.pose("r1"), pose(0.0))
    a.publish(keys.pose("r2"), pose(1.5, robot="r2"))
    received = await asyncio.wait_for(sub.get(), 5)
    assert received.key == "lgr/r2/pose" and keys.robot_of(received.key) == "r2"
    assert received.message.pose.x == 1.5
    assert b.counters.get("bus_received", key_expr=keys.pose()) >= 2


async def test_garbage_is_dropped_and_counted_and_the_subscriber_keeps_going(pair):
    a, b = pair
    sub = b.subscribe(keys.pose(), PoseMessage, latest=False)
    await connected(a, sub, keys.pose("r1"), pose(0.0))
    a.publish_bytes(keys.pose("r1"), b"\x00garbage\xff")
    a.publish_bytes(keys.pose("r1"), wire.encode(CaptureCommand(episode_id="e", viewpoint=0)))  # wrong type
    a.publish(keys.pose("r1"), pose(7.0))
    received = await asyncio.wait_for(sub.get(), 5)
    assert received.message.pose.x == 7.0
    assert b.counters.get("bus_invalid", key_expr=keys.pose()) == 2


async def test_latest_only_keeps_the_newest_frame_per_key(pair):
    a, b = pair
    sub = b.subscribe(keys.pose(), PoseMessage, latest=True)
    await connected(a, sub, keys.pose("r1"), pose(0.0))
    for x in range(1, 6):
        a.publish(keys.pose("r1"), pose(float(x)))
    a.publish(keys.pose("r2"), pose(9.0, robot="r2"))
    await until(lambda: b.counters.get("bus_dropped_stale", key_expr=keys.pose()) >= 4)
    first = await asyncio.wait_for(sub.get(), 5)
    second = await asyncio.wait_for(sub.get(), 5)
    assert (first.key, first.message.pose.x) == ("lgr/r1/pose", 5.0)
    assert (second.key, second.message.pose.x) == ("lgr/r2/pose", 9.0)


async def test_query_round_trip_and_typed_errors(pair):
    a, b = pair

    async def capture(command: CaptureCommand, key: str) -> CaptureResult:
        if command.episode_id == "missing":
            raise EpisodeError("no episode 'missing' is loaded")
        if command.episode_id == "boom":
            raise RuntimeError("bug")
        return CaptureResult(episode_id=command.episode_id, viewpoint=command.viewpoint, views=keys.robot_of(key) == "r1")

    b.queryable(keys.sim("capture"), CaptureCommand, capture)

    async def ask(episode: str):
        return await a.query(keys.sim("capture", "r1"), CaptureCommand(episode_id=episode, viewpoint=2),
                             CaptureResult, timeout_s=2)

    for _ in range(50):  # until the peers see each other
        try:
            result = await ask("e1")
            break
        except QueryTimeout:
            await asyncio.sleep(0.1)
    assert (result.episode_id, result.viewpoint, result.views) == ("e1", 2, 1)
    with pytest.raises(RemoteError) as missing:
        await ask("missing")
    assert missing.value.code == ErrorCode.NO_EPISODE
    with pytest.raises(RemoteError) as crashed:
        await ask("boom")
    assert crashed.value.code == ErrorCode.INTERNAL and "bug" in crashed.value.remote.message
    assert (await ask("e2")).episode_id == "e2"  # the queryable survived both


async def test_invalid_query_payload_is_answered_with_an_error(pair):
    a, b = pair

    async def never(command, key):
        raise AssertionError("must not be called")

    b.queryable(keys.sim("move"), CaptureCommand, never)
    # A MoveResult where a CaptureCommand is expected.
    for _ in range(50):
        try:
            await a.query(keys.sim("move", "r1"), CaptureResult(), CaptureResult, timeout_s=2)
        except RemoteError as exc:
            assert exc.code == ErrorCode.INVALID_MESSAGE
            break
        except QueryTimeout:
            await asyncio.sleep(0.1)
    else:
        raise AssertionError("no answer")
    assert b.counters.get("bus_invalid", key_expr=keys.sim("move")) == 1


async def test_query_without_a_queryable_times_out(pair):
    a, _ = pair
    with pytest.raises(QueryTimeout, match="no answer"):
        await a.query(keys.sim("judge", "nobody"), CaptureCommand(episode_id="e", viewpoint=0), CaptureResult,
                      timeout_s=0.5)


async def test_loopback_delivers_in_publication_order_to_every_matching_subscriber():
    network = Loopback()
    a, b = LoopbackBus(network), LoopbackBus(network)
    every = b.subscribe(keys.pose(), PoseMessage, latest=False)
    own = a.subscribe(keys.pose("r2"), PoseMessage, latest=False)  # Zenoh delivers a session's own puts too
    for i in range(20):
        a.publish(keys.pose(f"r{1 + i % 2}"), pose(float(i), robot=f"r{1 + i % 2}"))
    got = [(await every.get()).message.pose.x for _ in range(20)]
    assert got == [float(i) for i in range(20)]
    assert [(await own.get()).message.pose.x for _ in range(10)] == [float(i) for i in range(1, 20, 2)]
    every.close()
    a.publish(keys.pose("r1"), pose(99.0))
    assert b.counters.get("bus_received", key_expr=keys.pose()) == 20
    with pytest.raises(AttributeError, match="no Zenoh session"):
        a.session
    a.close()
    b.close()


async def test_a_watcher_sees_valid_messages_in_order_and_counts_garbage(pair):
    a, b = pair
    seen: list[float] = []
    b.watch(keys.pose(), PoseMessage, lambda received: seen.append(received.message.pose.x))
    sub = b.subscribe(keys.pose(), PoseMessage, latest=False)
    await connected(a, sub, keys.pose("r1"), pose(0.0))
    a.publish_bytes(keys.pose("r1"), b"\x00garbage\xff")
    for x in (1.0, 2.0, 3.0):
        a.publish(keys.pose("r1"), pose(x))
    await until(lambda: seen[-1:] == [3.0])
    assert [x for x in seen if x > 0] == [1.0, 2.0, 3.0]
    assert b.counters.get("bus_invalid", key_expr=keys.pose()) == 1  # the watcher's (a subscription counts when read)


async def test_on_the_loopback_a_watcher_has_seen_a_publication_before_the_answer_that_follows_it():
    network = Loopback()
    service, client = LoopbackBus(network), LoopbackBus(network)
    seen: list[float] = []
    client.watch(keys.pose(), PoseMessage, lambda received: seen.append(received.message.pose.x))

    async def capture(command: CaptureCommand, key: str) -> CaptureResult:
        service.publish(keys.pose("r1"), pose(float(command.viewpoint)))
        return CaptureResult(episode_id=command.episode_id, viewpoint=command.viewpoint)

    service.queryable(keys.sim("capture"), CaptureCommand, capture)
    asked: list[str] = []
    network.watch_queries(lambda key, payload: asked.append(key))
    for viewpoint in (1, 2, 3):
        await client.query(keys.sim("capture", "r1"), CaptureCommand(episode_id="e", viewpoint=viewpoint), CaptureResult)
        assert seen[-1] == float(viewpoint)
    assert asked == [keys.sim("capture", "r1")] * 3
    service.close()
    client.close()
