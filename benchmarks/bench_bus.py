"""Zenoh adapter overhead: one-way latency of a full 8-view message through `lgr_common.bus`
(encode, publish, receive, validate, hand to asyncio) beside a bare zenoh put -> callback of the
same bytes. Two messages: a real capture by the simulator in the larger example house (8 × 320×240
RGB PNG + 16-bit depth PNG + instance ids, about 0.3 MB), and random pixels (3.5 MB, the worst
case for compression).

Sender and receiver are separate processes on loopback; both stamp CLOCK_MONOTONIC (shared by
all processes of the machine), and the receiver sends its stamp back, so the latency is truly
one way. Target: adapter under 1.5x the bare transport. The same adapter path on the in-memory
LoopbackBus (`bus.views_loopback_latency.*`, no transport at all) is the floor: what encoding,
validation and the hand-over to asyncio cost by themselves, back to back. Paced like the Zenoh
measure, one message after each 50 ms sleep (`bus.views_loopback_latency_paced.*`, beside bare
Zenoh), the same code runs several times slower: in a process that was idle, its code and data
are no longer in the caches.

The cost of the secure mode: the same adapter measure with both peers on `tls/` endpoints, each
presenting a certificate of a `lgr certs` deployment (mutual TLS), against the adapter on plain
`tcp/` (`bus.views_one_way_latency_tls.*`), shared memory off in both (on one machine Zenoh
would otherwise hand large payloads over shared memory and bypass the link, which is not what a
network sees); tcp and TLS runs alternate, three each, and the medians are over all their
rounds. User/password authentication costs only at the handshake, and access control runs on
a router (not in this peer-to-peer measure).
"""

from __future__ import annotations

import asyncio
import json
import os
import statistics
import struct
import subprocess
import sys
import time
from pathlib import Path

import zenoh

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks.common import emit, log  # noqa: E402
from lgr_common import keys, wire  # noqa: E402
from lgr_common.bus import Bus, Loopback, LoopbackBus, ZenohTransport, zenoh_config  # noqa: E402
from lgr_common.messages import ViewsMessage  # noqa: E402
from lgr_common.settings import LgrSettings  # noqa: E402
from tests.common.factories import views_message  # noqa: E402
from tests.conftest import free_port  # noqa: E402

ACK = "bench/ack"
ROUNDS = 40
PAUSE_S = 0.05
"""The sleep before each measured message (the frames of a robot come tens of ms apart)."""

RECEIVER = """
import asyncio, struct, sys, time, zenoh, json
from lgr_common import keys
from lgr_common.bus import Bus, ZenohTransport, zenoh_config
from lgr_common.messages import ViewsMessage
from lgr_common.settings import LgrSettings

mode = sys.argv[1]
extra = json.loads(sys.argv[4])
shm = extra.pop("shm", True)
settings = LgrSettings(zenoh_listen=[sys.argv[2]], zenoh_connect=[sys.argv[3]], **extra)

def config():
    config = zenoh_config(settings)
    if not shm:
        config.insert_json5("transport/shared_memory/enabled", "false")
    return config

async def adapter():
    loop = asyncio.get_running_loop()
    bus = Bus(ZenohTransport(zenoh.open(config()), loop), loop)
    sub = bus.subscribe(keys.views(), ViewsMessage)
    while True:
        received = await sub.get()
        t1 = time.monotonic()
        bus.session.put("bench/ack", struct.pack("<d", t1))

def bare():
    session = zenoh.open(config())
    def on_sample(sample):
        sample.payload.to_bytes()
        session.put("bench/ack", struct.pack("<d", time.monotonic()))
    sub = session.declare_subscriber("lgr/*/views", on_sample)
    while True:
        time.sleep(1)

asyncio.run(adapter()) if mode == "adapter" else bare()
"""


async def measure(mode: str, message: ViewsMessage, payload: bytes, tls: dict[str, dict[str, str]] | None = None,
                  shm: bool = True) -> list[float]:
    """`tls`: the sender's and the receiver's TLS settings (None: plain tcp); `shm`: Zenoh's
    shared memory between the two processes."""
    protocol = "tls" if tls else "tcp"
    sender_ep, receiver_ep = f"{protocol}/127.0.0.1:{free_port()}", f"{protocol}/127.0.0.1:{free_port()}"
    settings = LgrSettings(zenoh_listen=[sender_ep], zenoh_connect=[receiver_ep], **(tls or {}).get("sender", {}))
    config = zenoh_config(settings)
    if not shm:
        config.insert_json5("transport/shared_memory/enabled", "false")
    loop = asyncio.get_running_loop()
    bus = Bus(ZenohTransport(zenoh.open(config), loop), loop)
    acks: asyncio.Queue[float] = asyncio.Queue()
    ack_sub = bus.session.declare_subscriber(
        ACK, lambda s: loop.call_soon_threadsafe(acks.put_nowait, struct.unpack("<d", s.payload.to_bytes())[0]))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [os.environ.get("PYTHONPATH"), str(ROOT)]))}
    receiver = subprocess.Popen([sys.executable, "-c", RECEIVER, mode, receiver_ep, sender_ep,
                                 json.dumps({**(tls or {}).get("receiver", {}), "shm": shm})], env=env)
    key = keys.views("robot0")
    publisher = bus.session.declare_publisher(key)
    try:
        # Warm up until the receiver answers.
        while True:
            bus.publish(key, message)
            try:
                await asyncio.wait_for(acks.get(), 0.5)
                break
            except asyncio.TimeoutError:
                pass
        samples = []
        for _ in range(ROUNDS):
            await asyncio.sleep(PAUSE_S)
            t0 = time.monotonic()
            if mode == "adapter":
                bus.publish(key, message)  # includes encoding the message into its frame
            else:
                publisher.put(payload)
            t1 = await asyncio.wait_for(acks.get(), 10)
            samples.append((t1 - t0) * 1000.0)
        return samples
    finally:
        receiver.terminate()
        receiver.wait()
        ack_sub.undeclare()
        publisher.undeclare()
        bus.close()


async def loopback(message: ViewsMessage, pause_s: float = 0.0) -> list[float]:
    """The same adapter path (encode, publish, validate, hand to a consumer) on the in-memory
    LoopbackBus: no transport at all, the floor of what the adapter itself costs. `pause_s`:
    sleep before each message, as the Zenoh measure does (0: back to back)."""
    network = Loopback()
    sender, receiver = LoopbackBus(network), LoopbackBus(network)
    sub = receiver.subscribe(keys.views(), ViewsMessage)
    key = keys.views("robot0")
    samples = []
    for _ in range(ROUNDS):
        if pause_s:
            await asyncio.sleep(pause_s)
        t0 = time.monotonic()
        sender.publish(key, message)
        await sub.get()
        samples.append((time.monotonic() - t0) * 1000.0)
    sender.close()
    receiver.close()
    return samples


def rendered_views() -> ViewsMessage:
    from lgr_common.messages import HouseRef
    from lgr_simulator import Simulator

    simulator = Simulator()
    house = json.loads((ROOT / "data" / "houses" / "procthor_4room_mq1.json").read_text())
    simulator.load_house(HouseRef(house_id="procthor_4room_mq1", house=house))
    pose = simulator.ground_truth.sample_poses(1, 0)[0]
    message = simulator.views_at(pose.x, pose.z)
    simulator.close()
    return message


def tls_settings(directory: Path) -> dict[str, dict[str, str]]:
    """Mutual TLS between two peers, with certificates of a fresh `lgr certs` deployment."""
    from lgr_cli.certs import DEFAULT_HOSTS, generate

    generate(directory, list(DEFAULT_HOSTS), days=1)
    return {role: {"zenoh_tls_ca": str(directory / "ca.pem"), "zenoh_tls_cert": str(directory / f"{name}.pem"),
                   "zenoh_tls_key": str(directory / f"{name}.key")}
            for role, name in (("sender", "simulator"), ("receiver", "perception"))}


async def main() -> None:
    import tempfile

    with tempfile.TemporaryDirectory() as secrets:
        tls = tls_settings(Path(secrets))
        for kind, message in (("rendered", rendered_views()), ("noise", views_message(seed=0, noise=True)[0])):
            payload = wire.encode(message)
            log(f"bench_bus: {kind} 8-view frame of {len(payload) / 1e6:.2f} MB, {ROUNDS} rounds each")
            bare = await measure("bare", message, payload)
            adapter = await measure("adapter", message, payload)
            emit(f"bus.views_one_way_latency.{kind}", statistics.median(adapter), "ms", "bare zenoh put/callback",
                 statistics.median(bare), bytes=len(payload))
            emit(f"bus.views_loopback_latency.{kind}", statistics.median(await loopback(message)), "ms",
                 "the adapter over Zenoh", statistics.median(adapter), bytes=len(payload))
            # The same floor paced like the Zenoh measure (a message after each 50 ms sleep): what
            # the adapter's own code costs in a process that was idle, beside bare Zenoh's latency.
            emit(f"bus.views_loopback_latency_paced.{kind}", statistics.median(await loopback(message, PAUSE_S)),
                 "ms", "bare zenoh put/callback", statistics.median(bare), bytes=len(payload))
            plain, secure = [], []
            for _ in range(3):  # alternate, so that a noisy spell of the machine hits both
                plain_run = await measure("adapter", message, payload, shm=False)
                secure_run = await measure("adapter", message, payload, tls, shm=False)
                log(f"bench_bus: {kind} tcp {statistics.median(plain_run):.2f} ms, "
                    f"tls {statistics.median(secure_run):.2f} ms (medians of one run each)")
                plain, secure = plain + plain_run, secure + secure_run
            emit(f"bus.views_one_way_latency_tls.{kind}", statistics.median(secure), "ms",
                 "the adapter over tcp (shared memory off in both)", statistics.median(plain), bytes=len(payload))


if __name__ == "__main__":
    asyncio.run(main())
