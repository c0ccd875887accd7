"""The Rerun view: `lgr eval --rerun FILE.rrd` and the bus tap write recordings that Rerun's own
reader (`rerun.chunk.RrdReader`) reads back with every entity of the issue in place."""

from __future__ import annotations

import asyncio
import io
import json
import os
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

rr = pytest.importorskip("rerun", reason="rerun-sdk is not installed (make venv installs lgr-cli[rerun])")
from rerun.chunk import RrdReader  # noqa: E402

from lgr_cli.observe.rerun_view import RerunView, parse_sink  # noqa: E402
from lgr_cli.observe.tap import BusTap  # noqa: E402
from lgr_common import keys  # noqa: E402
from lgr_common.bus import Bus  # noqa: E402
from lgr_common.messages import MapState, PoseMessage, RobotPose  # noqa: E402

from tests.cli.observe.browser import Browser, chromium  # noqa: E402
from tests.conftest import HOUSES, REPO, free_port  # noqa: E402

ARTIFACTS = Path(os.environ.get("LGR_TEST_ARTIFACTS", REPO / "out" / "test-artifacts"))
"""Where tests leave pictures for a person to look at (`out/` is not versioned)."""

WORLD = ["occupancy", "score_map", "frontiers", "frontier_cells", "objects", "robot", "robot/heading",
         "path/driven", "path/planned", "target/ground_truth"]


def entities(reader: RrdReader, store) -> dict[str, list]:
    out: dict[str, list] = {}
    for chunk in reader.stream(store=store):
        out.setdefault(chunk.entity_path, []).append(chunk)
    return out


def column(chunks: list, suffix: str) -> list:
    """Every value of the component column ending in `suffix` (e.g. `Points3D:labels`), all rows
    in order, flattened."""
    values = []
    for chunk in chunks:
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            if name.endswith(suffix):
                for row in batch.column(name).to_pylist():
                    values += row if isinstance(row, list) else [] if row is None else [row]
    return values


def viewpoints(chunks: list) -> set[int]:
    found = set()
    for chunk in chunks:
        batch = chunk.to_record_batch()
        if "viewpoint" in batch.schema.names:
            found |= {v for v in batch.column("viewpoint").to_pylist() if v is not None}
    return found


@pytest.fixture(scope="module")
def evaluation(tmp_path_factory) -> tuple[Path, dict]:
    """A 2-episode `lgr eval --rerun FILE.rrd` (one episode, two policies, two viewpoints each)."""
    import contextlib
    import io

    from lgr_eval.commands.eval import main

    tmp = tmp_path_factory.mktemp("rerun")
    rrd, mcap = tmp / "run.rrd", tmp / "run.mcap"
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        code = main(["--house", str(HOUSES / "procthor_4room_mq1.json"), "--episodes", "1", "--policies",
                     "random,lgr-fused", "--max-viewpoints", "2", "--pictures", "0", "--out", str(tmp / "out"),
                     "--rerun", str(rrd), "--record", str(mcap)])
    assert code == 0 and f"rerun: {rrd} (2 episodes" in printed.getvalue() and f"mcap: {mcap}" in printed.getvalue()
    episodes = {e["policy"]: e for e in json.loads((tmp / "out" / "results.json").read_text())["episodes"]}
    return rrd, episodes


def test_lgr_eval_record_writes_every_message_of_every_episode(evaluation) -> None:
    from lgr_cli.observe.bag import count_messages, read_bag
    from lgr_common.messages import NavigateResult, ViewsMessage

    rrd, episodes = evaluation
    counts = count_messages(rrd.with_suffix(".mcap"))
    viewpoints = sum(e["viewpoints"] for e in episodes.values())
    assert counts["lgr/eval0/views"] == counts["lgr/eval0/detections"] == counts["lgr/eval0/map"] == viewpoints
    assert counts["lgr/eval0/sim/reset"] == 2 and counts["lgr/eval0/sim/judge"] == 2
    assert counts["lgr/eval0/navigator/run"] == 4  # each command and its result
    # The simulator publishes a pose after every reset and every move.
    assert counts["lgr/eval0/pose"] == counts["lgr/eval0/sim/reset"] + counts["lgr/eval0/sim/move"]
    assert counts["lgr/eval0/sim/move"] >= 1
    results = [r.message for r in read_bag(rrd.with_suffix(".mcap"), ["lgr/*/navigator/run"])
               if isinstance(r.message, NavigateResult)]
    assert sorted(r.policy for r in results) == ["lgr-fused", "random"]
    first = next(r.message for r in read_bag(rrd.with_suffix(".mcap"), ["lgr/*/views"]))
    assert isinstance(first, ViewsMessage) and len(first.views) == 8 and first.viewpoint == 0


def test_lgr_up_runs_the_rerun_tap_beside_the_services() -> None:
    from lgr_cli.up import specs

    plain = specs(["mapper"], 0)
    with_rerun = specs(["mapper"], 0, "web")
    assert [s.name for s in plain] == ["mapper"] and [s.name for s in with_rerun] == ["mapper", "rerun"]
    assert with_rerun[-1].argv[-3:] == ["rerun", "--sink", "web"]


def test_lgr_rerun_taps_the_bus_into_a_file(mesh, tmp_path) -> None:
    """`lgr rerun --sink FILE.rrd` as a process: what is published reaches the file."""
    from tests.common.factories import views_message as noisy_views

    out = tmp_path / "tap.rrd"
    env = {**os.environ, **mesh.env("rerun"), "PYTHONPATH": str(REPO)}
    process = subprocess.Popen([sys.executable, "-m", "lgr_cli", "rerun", "--sink", str(out), "--duration", "8"],
                               env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)

    async def publish() -> None:
        bus = Bus.open(mesh.settings("publisher"))
        message, _ = noisy_views(seed=1, robot="r3", episode="cli", viewpoint=0, noise=False)
        try:
            while process.poll() is None:
                bus.publish(keys.views("r3"), message)
                await asyncio.sleep(0.5)
        finally:
            bus.close()

    asyncio.run(asyncio.wait_for(publish(), 60))
    output = process.stdout.read()
    assert process.returncode == 0, output
    assert "1 recordings" in output and f"wrote {out}" in output
    reader = RrdReader(out)
    (store,) = reader.recordings()
    assert store.recording_id == "r3/cli" and "/r3/views/7/rgb" in entities(reader, store)


def test_lgr_eval_rerun_records_every_episode_with_its_views_map_and_ranking(evaluation) -> None:
    rrd, episodes = evaluation
    reader = RrdReader(rrd)
    recordings = {s.recording_id: s for s in reader.recordings()}
    assert sorted(recordings) == ["eval0/procthor_4room_mq1-s0-e000-lgr-fused", "eval0/procthor_4room_mq1-s0-e000-random"]
    assert {s.application_id for s in recordings.values()} == {"lgr"}
    for policy, store in ((p, recordings[f"eval0/procthor_4room_mq1-s0-e000-{p}"]) for p in ("random", "lgr-fused")):
        found = entities(reader, store)
        root = "/eval0"
        missing = [e for e in [f"{root}/world/{w}" for w in WORLD]
                   + [f"{root}/views/{i}/{k}" for i in range(8) for k in ("rgb", "depth", "detections", "ranker")]
                   + [f"{root}/ranking", f"{root}/episode", f"{root}/metrics/frontiers"] if e not in found]
        assert not missing, f"{policy}: missing {missing}"
        assert viewpoints(found[f"{root}/views/0/rgb"]) == set(range(episodes[policy]["viewpoints"]))
        assert column(found[f"{root}/views/3/rgb"], "EncodedImage:media_type") == ["image/png"] * 2
        labels = column(found[f"{root}/world/frontiers"], "Points3D:labels")
        assert labels and any(" #1 " in label for label in labels)
        assert column(found[f"{root}/world/target/ground_truth"], "LineStrips3D:strips")  # the television
        text = "".join(str(t) for t in column(found[f"{root}/ranking"], "TextDocument:text"))
        assert "| view | heading | rank | room | score | objects |" in text
        episode = str(column(found[f"{root}/episode"], "TextDocument:text")[-1])
        assert f"policy `{policy}`" in episode and "target: **television**" in episode
        assert f"stop: {episodes[policy]['stop_reason']}" in episode and "success: no" in episode


def test_the_bus_tap_feeds_the_same_view_and_a_missing_viewer_breaks_nothing(mesh, tmp_path) -> None:
    from tests.mapper.mapper_scenes import detections_message, room, views_message

    scene = room(6.0, 4.0)
    views = views_message(scene, 2.0, 1.5, robot_id="r7", episode_id="live", viewpoint=0)
    detections = detections_message(views, {2: [("bed", (3.0, 0.4, 3.0))]})

    async def publish() -> int:
        from lgr_mapper.core import MapperCore, process_viewpoint
        from lgr_mapper.settings import MapperSettings

        core = MapperCore(MapperSettings().mapper_config(), "r7", "live")
        state: MapState = await process_viewpoint(core, views, detections, None)
        publisher = Bus.open(mesh.settings("publisher", members=("tap",)))
        tapping = Bus.open(mesh.settings("tap"))
        view = RerunView(parse_sink(str(tmp_path / "live.rrd")))
        tap = BusTap(tapping.session, "lgr/**", lambda t: view.observe(t.key, t.message))
        try:
            for _ in range(100):  # until the tap hears the publisher
                publisher.publish(keys.pose("r7"), PoseMessage(robot_id="r7", episode_id="live", pose=RobotPose(x=2, z=1.5)))
                await asyncio.sleep(0.1)
                if tap.counters.get("tap_received"):
                    break
            publisher.publish(keys.views("r7"), views)
            publisher.publish(keys.detections("r7"), detections)
            publisher.publish(keys.map_state("r7"), state)
            publisher.publish_bytes(keys.pose("r7"), b"not a frame")
            for _ in range(100):
                if tap.counters.get("tap_received") >= 4 and tap.counters.get("tap_invalid") == 1:
                    break
                await asyncio.sleep(0.1)
        finally:
            tap.close()
            publisher.close()
            tapping.close()
            view.close()
        return int(tap.counters.get("tap_invalid"))

    assert asyncio.run(publish()) == 1
    reader = RrdReader(tmp_path / "live.rrd")
    (store,) = reader.recordings()
    assert store.recording_id == "r7/live"
    found = entities(reader, store)
    for entity in ("/r7/views/2/detections", "/r7/views/0/depth", "/r7/world/occupancy", "/r7/world/frontiers",
                   "/r7/world/robot", "/r7/world/objects"):
        assert entity in found, entity
    assert column(found["/r7/views/2/detections"], "Boxes2D:labels") == ["bed 0.90"]

    # A viewer that is not running: nothing waits for it, what it would have shown is counted.
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    absent = RerunView(parse_sink(f"rerun+http://127.0.0.1:{port}/proxy"))
    for viewpoint in range(5):
        absent.observe(keys.views("r7"), views.model_copy(update={"viewpoint": viewpoint}))
    absent.close()
    assert (absent.recordings, absent.dropped, absent.failures) == (0, 5, 0)

    # One that is: it gets the recording (a gRPC server of the SDK's own stands in for it).
    server = rr.RecordingStream("viewer-stand-in", recording_id="server")
    url = server.serve_grpc(grpc_port=free_port())
    present = RerunView(parse_sink(url))
    for viewpoint in range(3):
        present.observe(keys.views("r7"), views.model_copy(update={"viewpoint": viewpoint}))
    present.close()
    server.disconnect()
    assert (present.recordings, present.dropped, present.failures, present.unreachable) == (1, 0, 0, False)


def test_sinks_are_parsed_or_refused_clearly() -> None:
    assert parse_sink("run.rrd").kind == "file"
    assert parse_sink("rerun+http://10.0.0.5:9876/proxy").target == "rerun+http://10.0.0.5:9876/proxy"
    web = parse_sink("web:9100:9900")
    assert (web.kind, web.web_port, web.grpc_port) == ("web", 9100, 9900)
    assert parse_sink("spawn").kind == "spawn"
    for bad in ("run.txt", "web:x"):
        with pytest.raises(ValueError, match="bad Rerun sink"):
            parse_sink(bad)


def test_the_web_viewer_shows_the_recording_in_headless_chromium(evaluation) -> None:
    """The SDK's own web viewer (served by the `rerun` binary the wheel ships) with the recording
    loaded, screenshotted for a person: out/test-artifacts/rerun-web-viewer.png."""
    from PIL import Image

    from lgr_cli.observe.rerun_view import rerun_cli

    if chromium() is None:
        pytest.skip("no chromium on PATH (apt-get install chromium) to screenshot the Rerun web viewer")
    rrd, _ = evaluation
    web, grpc = free_port(), free_port()
    server = subprocess.Popen([rerun_cli(), "--serve-web", str(rrd), "--bind", "127.0.0.1", "--web-viewer-port",
                               str(web), "--port", str(grpc), "--renderer", "webgl"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        for _ in range(100):
            try:
                urllib.request.urlopen(f"http://127.0.0.1:{web}/", timeout=1)
                break
            except OSError:
                time.sleep(0.2)
        url = f"http://127.0.0.1:{web}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc}%2Fproxy&renderer=webgl"
        colours = 0
        with Browser(1600, 1000) as browser:
            browser.open(url)
            for _ in range(24):  # the viewer is WebAssembly: it draws well after the page has loaded
                time.sleep(5)
                png = browser.screenshot()
                colours = len(Image.open(io.BytesIO(png)).convert("RGB").getcolors(1 << 24) or [])
                if colours > 3000:  # past the splash screen: give it a moment to draw all it received
                    time.sleep(10)
                    png = browser.screenshot()
                    break
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        (ARTIFACTS / "rerun-web-viewer.png").write_bytes(png)
    finally:
        server.terminate()
        server.wait(10)
    assert colours > 3000, f"the viewer never drew the recording (see {ARTIFACTS / 'rerun-web-viewer.png'})"
