"""Recordings of the bus in MCAP (the ROS 2 bag format): `lgr record` and `lgr replay`.

    lgr record --out run.mcap [--key 'lgr/**'] [--duration S]   # until Ctrl-C
    lgr replay run.mcap [--rate 1|2|max] [--key 'lgr/*/views' --key ...]

The file, as Foxglove and the `mcap` tools read it:
- one channel per concrete key (`lgr/robot0/views`) and message type (a query key recorded by
  `lgr eval --record` carries the command and its result: two channels of the same topic),
  `message_encoding` **json**: the message as pydantic writes it (`model_dump_json()`, binary
  blobs such as PNG images as base64 text);
- one schema per message type, named `lgr_common.messages.<Model>.v<version>` (for example
  `lgr_common.messages.ViewsMessage.v1`), `schema_encoding` **jsonschema**: the model's JSON
  Schema; the channel's metadata repeats the model and version (`lgr_model`, `lgr_version`);
- `log_time`: when the recorder received the message (ns since the epoch); `publish_time`: the
  message's own `time_s` where it has one (the simulator's clock), else the same as log_time.

Replay validates every message against its model again and publishes it on its key, spaced as
recorded (`--rate 1`, or faster with a larger factor) or back to back (`--rate max`). Only
pub/sub traffic is on the file: queries (reset, capture, move, feedback, ...) are request/reply
and no subscriber sees them, as in a rosbag of topics. So replaying an episode's views, poses and
detections into a fresh mapper rebuilds its map; its score map needs the episode's target,
which the navigator sends with a feedback query, so send that first (see the test).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import logging
import signal
import sys
import threading
import time
from collections import Counter
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import zenoh
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from lgr_common import keys
from lgr_common.bus import Bus
from lgr_common.errors import ContractError
from lgr_common.messages.base import Message
from lgr_common.metrics import Counters

from lgr_cli.observe.tap import MESSAGE_TYPES, BusTap, Tapped

log = logging.getLogger(__name__)

SCHEMA_PREFIX = "lgr_common.messages."
MESSAGE_ENCODING, SCHEMA_ENCODING = "json", "jsonschema"
PROFILE = "lgr"


def schema_name(model: type[Message]) -> str:
    return f"{SCHEMA_PREFIX}{model.__name__}.v{_version(model)}"


def _version(model: type[Message]) -> int:
    """The message version (`Message.version`); a model whose `version` field means something
    else (`Health.version` is the service's own version) is at version 1 of its shape."""
    default = model.model_fields["version"].default
    return default if isinstance(default, int) else 1


def model_of(name: str) -> type[Message]:
    """The model a schema name stands for; ContractError for an unknown name or version."""
    if not name.startswith(SCHEMA_PREFIX):
        raise ContractError(f"not an LGR schema: {name!r}")
    model_name, _, version = name[len(SCHEMA_PREFIX):].rpartition(".v")
    model = MESSAGE_TYPES.get(model_name)
    if model is None or str(_version(model)) != version:
        raise ContractError(f"unknown LGR schema {name!r} (this version knows {sorted(MESSAGE_TYPES)})")
    return model


class BagWriter:
    """Messages in, an MCAP file out; thread-safe."""

    def __init__(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self._file = open(path, "wb")
        self._writer = Writer(self._file, compression=CompressionType.ZSTD)
        self._writer.start(profile=PROFILE, library="lgr")
        self._schemas: dict[type[Message], int] = {}
        self._channels: dict[tuple[str, type[Message]], int] = {}
        self._sequence = 0
        self._lock = threading.Lock()
        self.counts: Counter[str] = Counter()

    def write(self, key: str, message: Message, log_time_ns: int | None = None) -> None:
        log_time_ns = time.time_ns() if log_time_ns is None else log_time_ns
        model = type(message)
        time_s = getattr(message, "time_s", 0.0)
        publish_ns = int(time_s * 1e9) if time_s else log_time_ns
        data = message.model_dump_json().encode()
        with self._lock:
            channel = self._channels.get((key, model))
            if channel is None:
                schema = self._schemas.get(model)
                if schema is None:
                    schema = self._schemas[model] = self._writer.register_schema(
                        schema_name(model), SCHEMA_ENCODING, json.dumps(model.model_json_schema()).encode())
                channel = self._channels[(key, model)] = self._writer.register_channel(
                    key, MESSAGE_ENCODING, schema, {"lgr_model": model.__name__, "lgr_version": str(_version(model))})
            self._writer.add_message(channel, log_time_ns, data, publish_ns, self._sequence)
            self._sequence += 1
            self.counts[key] += 1

    def close(self) -> None:
        with self._lock:
            if not self._file.closed:
                self._writer.finish()
                self._file.close()


class Recorder:
    """A bus tap that writes what it hears to an MCAP file.

    `capacity` frames may wait for the disk; past that the newest are dropped and counted
    (`tap_dropped`): recording never slows the robot."""

    def __init__(self, session: zenoh.Session, path: Path, key_expr: str = f"{keys.ROOT}/**",
                 capacity: int = 4096) -> None:
        self.bag = BagWriter(path)
        self.tap = BusTap(session, key_expr, self._write, capacity=capacity)

    def _write(self, tapped: Tapped) -> None:
        self.bag.write(tapped.key, tapped.message, tapped.time_ns)

    @property
    def counters(self) -> Counters:
        return self.tap.counters

    def close(self) -> Counter[str]:
        self.tap.close()
        self.bag.close()
        return self.bag.counts


@dataclass(frozen=True)
class Recorded:
    key: str
    message: Message
    log_time_ns: int


def read_bag(path: Path, key_exprs: Iterable[str] | None = None) -> Iterator[Recorded]:
    """Every message of an MCAP file written by `lgr record`, in log-time order, validated;
    `key_exprs` keeps only the keys that intersect one of them."""
    exprs = [zenoh.KeyExpr(k) for k in key_exprs] if key_exprs else None
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        for schema, channel, record in reader.iter_messages(log_time_order=True):
            if exprs is not None and not any(e.intersects(zenoh.KeyExpr(channel.topic)) for e in exprs):
                continue
            if schema is None or channel.message_encoding != MESSAGE_ENCODING:
                raise ContractError(f"{path}: channel {channel.topic} is not an LGR channel")
            model = model_of(schema.name)
            try:
                message = model.model_validate_json(record.data)
            except ValueError as exc:
                raise ContractError(f"{path}: invalid {model.__name__} on {channel.topic} at {record.log_time}: "
                                    f"{exc}") from None
            yield Recorded(channel.topic, message, record.log_time)


def count_messages(path: Path) -> dict[str, int]:
    """Messages per key, from the file's summary."""
    with open(path, "rb") as stream:
        summary = make_reader(stream).get_summary()
    if summary is None or summary.statistics is None:
        return {}
    counts: Counter[str] = Counter()
    for cid, n in summary.statistics.channel_message_counts.items():
        counts[summary.channels[cid].topic] += n
    return dict(counts)


async def replay(bus: Bus, path: Path, rate: float | None = 1.0, key_exprs: Iterable[str] | None = None) -> Counter[str]:
    """Publish a recording again; `rate` None is as fast as possible, else a speed factor on the
    recorded spacing. Returns the messages published per key."""
    published: Counter[str] = Counter()
    started, first = time.monotonic(), None
    for recorded in read_bag(path, key_exprs):
        if rate is not None:
            first = recorded.log_time_ns if first is None else first
            delay = (recorded.log_time_ns - first) / 1e9 / rate - (time.monotonic() - started)
            if delay > 0:
                await asyncio.sleep(delay)
        bus.publish(recorded.key, recorded.message)
        published[recorded.key] += 1
        if rate is None and published.total() % 64 == 0:
            await asyncio.sleep(0)  # let the session breathe
    return published


def _rate(text: str) -> float | None:
    if text == "max":
        return None
    value = float(text)
    if value <= 0:
        raise argparse.ArgumentTypeError("the rate must be > 0 or `max`")
    return value


def record_main(argv: list[str] | None = None) -> int:
    """`lgr record --out FILE.mcap [--key 'lgr/**'] [--duration S]`: the bus into an MCAP file."""
    from lgr_common.logs import setup_logging
    from lgr_common.settings import LgrSettings

    parser = argparse.ArgumentParser(prog="lgr record", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, required=True, help="the MCAP file to write")
    parser.add_argument("--key", default=f"{keys.ROOT}/**", help="Zenoh key expression (default lgr/**)")
    parser.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    parser.add_argument("--log-level", default="WARNING")
    args = parser.parse_args(argv)
    setup_logging("record", args.log_level)

    async def run() -> Recorder:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
        bus = Bus.open(LgrSettings())
        recorder = Recorder(bus.session, args.out, args.key)
        print(f"lgr record: {args.key} -> {args.out} (Ctrl-C stops)", file=sys.stderr, flush=True)
        try:
            await asyncio.wait_for(stop.wait(), args.duration)
        except asyncio.TimeoutError:
            pass
        finally:
            recorder.close()
            bus.close()
        return recorder

    recorder = asyncio.run(run())
    counts = recorder.bag.counts
    for key in sorted(counts):
        print(f"{counts[key]:>8}  {key}")
    dropped = recorder.counters.get("tap_dropped")
    print(f"lgr record: {counts.total()} messages on {len(counts)} keys in {args.out}"
          + (f"; {dropped:.0f} dropped (disk too slow)" if dropped else ""), file=sys.stderr)
    return 0


def replay_main(argv: list[str] | None = None) -> int:
    """`lgr replay FILE.mcap [--rate 1|max] [--key EXPR ...]`: publish a recording again."""
    from lgr_common.logs import setup_logging
    from lgr_common.settings import LgrSettings

    parser = argparse.ArgumentParser(prog="lgr replay", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("file", type=Path, help="an MCAP file written by `lgr record`")
    parser.add_argument("--rate", type=_rate, default=1.0, help="speed factor on the recorded pace, or max (default 1)")
    parser.add_argument("--key", action="append", default=None,
                        help="only keys intersecting this Zenoh key expression (repeatable; default all)")
    parser.add_argument("--connect-wait", type=float, default=1.0,
                        help="seconds to let the Zenoh peers connect before publishing (default 1)")
    parser.add_argument("--log-level", default="WARNING")
    args = parser.parse_args(argv)
    setup_logging("replay", args.log_level)
    if not args.file.is_file():
        parser.error(f"no such file: {args.file}")

    async def run() -> Counter[str]:
        bus = Bus.open(LgrSettings())
        try:
            await asyncio.sleep(args.connect_wait)
            return await replay(bus, args.file, args.rate, args.key)
        finally:
            bus.close()

    try:
        published = asyncio.run(run())
    except ContractError as exc:
        print(f"lgr replay: {exc.message}", file=sys.stderr)
        return 1
    print(f"lgr replay: {published.total()} messages on {len(published)} keys from {args.file}", file=sys.stderr)
    return 0
