"""`RerunView`: the queue `observe` fills and the thread that does the Rerun work, one recording
per episode, with the live viewer's subprocess where the sink asks for one."""

from __future__ import annotations

import logging
import queue
import shutil
import socket
import subprocess
import tempfile
import threading
import time
from collections import OrderedDict
from pathlib import Path
from urllib.parse import urlsplit

import numpy as np
import rerun as rr

from lgr_common import keys
from lgr_common.messages.base import Message

from lgr_cli.observe.rerun_view.entities import APPLICATION_ID, DEFAULT_GRPC_PORT, log_ground_truth
from lgr_cli.observe.rerun_view.episode import EpisodeLog
from lgr_cli.observe.rerun_view.layout import blueprint
from lgr_cli.observe.rerun_view.sinks import Sink, rerun_cli

log = logging.getLogger(__name__)


class RerunView:
    """Contract messages in, one Rerun recording per episode out. Thread-safe: callers only
    queue; one thread of the view's own does the Rerun work, in arrival order."""

    def __init__(self, sink: Sink, max_open: int = 16, capacity: int = 256) -> None:
        self.sink, self.max_open = sink, max_open
        self.episodes: OrderedDict[tuple[str, str], EpisodeLog] = OrderedDict()
        self.recordings = 0
        self.skipped = 0
        self.dropped = 0
        """Messages a live sink let go because its viewer did not keep up (or is not there)."""
        self.failures = 0
        self.unreachable = False
        """Whether a live sink's viewer could not be reached when closing."""
        self._up: bool | None = None
        self._probed_at = -1e9
        self._queue: queue.Queue = queue.Queue(maxsize=capacity)
        self._closed = False
        self._url: str | None = None
        self._parts: list[Path] = []
        self._parts_dir: Path | None = None
        self._hub: rr.RecordingStream | None = None
        self._flush_s = 60.0 if sink.kind == "file" else 1.0
        """How long closing waits for a recording to be written out; a viewer that is not there
        must not hold anything up for long."""
        if sink.kind == "file":
            Path(sink.target).parent.mkdir(parents=True, exist_ok=True)
            self._parts_dir = Path(tempfile.mkdtemp(prefix=".lgr-rerun-", dir=Path(sink.target).parent))
        elif sink.kind == "grpc":
            self._url = sink.target
        elif sink.kind == "web":
            # A hub stream owns the gRPC server the web viewer reads; episodes connect to it.
            self._hub = rr.RecordingStream(APPLICATION_ID, recording_id="lgr-live")
            self._url = self._hub.serve_grpc(grpc_port=sink.grpc_port)
            rr.serve_web_viewer(web_port=sink.web_port, open_browser=False, connect_to=self._url)
            log.info("Rerun web viewer at http://127.0.0.1:%d (gRPC %s)", sink.web_port, self._url)
        elif sink.kind == "spawn":
            self._hub = rr.RecordingStream(APPLICATION_ID, recording_id="lgr-live")
            self._hub.spawn(port=sink.grpc_port, connect=False)
            self._url = f"rerun+http://127.0.0.1:{sink.grpc_port}/proxy"
        self._thread = threading.Thread(target=self._work, name="rerun view", daemon=True)
        self._thread.start()

    @property
    def url(self) -> str | None:
        """The gRPC URL recordings stream to (None for a file sink)."""
        return self._url

    def _episode(self, robot: str, episode_id: str) -> EpisodeLog:
        key = (robot, episode_id)
        episode = self.episodes.get(key)
        if episode is not None:
            self.episodes.move_to_end(key)
            return episode
        if self.sink.kind == "grpc" and not self._reachable():
            raise ViewerAway(self._url)
        rec = rr.RecordingStream(APPLICATION_ID, recording_id=f"{robot}/{episode_id}")
        if self._parts_dir is not None:
            part = self._parts_dir / f"{len(self._parts):05d}.rrd"
            self._parts.append(part)
            rec.save(part)
        else:
            rec.connect_grpc(self._url)
        rec.send_recording_name(episode_id)
        episode = self.episodes[key] = EpisodeLog(rec, robot, episode_id)
        self.recordings += 1
        rec.log(f"/{robot}/world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        while len(self.episodes) > self.max_open:
            _, old = self.episodes.popitem(last=False)
            self._finish(old)
        return episode

    def observe(self, key: str, message: Message) -> None:
        """Log a message as it travelled on `key` (messages without an episode are skipped).
        Returns at once: the Rerun work is done on the view's own thread. A file sink waits for
        room in the queue (a recording keeps everything); a live one drops and counts
        (`dropped`) when the viewer cannot keep up, or is not there."""
        episode_id = getattr(message, "episode_id", None)
        if not episode_id:
            self.skipped += 1
            return
        try:
            robot = keys.robot_of(key)
        except ValueError:
            robot = getattr(message, "robot_id", None) or "robot"
        self._put((robot, episode_id, message))

    def ground_truth(self, robot: str, episode_id: str, footprints: list[np.ndarray]) -> None:
        self._put((robot, episode_id, list(footprints)))

    def _put(self, item: tuple) -> None:
        if self._closed:
            return
        if self.sink.kind == "file":
            self._queue.put(item)
            return
        try:
            self._queue.put_nowait(item)
        except queue.Full:
            self.dropped += 1

    def _reachable(self) -> bool:
        """Whether the viewer's gRPC port answers (checked at most every 2 s): the SDK would
        block 5 s connecting to a port where nothing listens, and as long again to let go."""
        now = time.monotonic()
        if now - self._probed_at >= 2.0:
            self._probed_at = now
            url = urlsplit(self._url.replace("rerun+", "", 1) if self._url else "")
            try:
                with socket.create_connection((url.hostname or "127.0.0.1", url.port or DEFAULT_GRPC_PORT), 0.2):
                    self._up = True
            except OSError:
                if self._up is not False:
                    log.warning("rerun: no viewer at %s; dropping until one is there", self._url)
                self._up = False
        return bool(self._up)

    def _work(self) -> None:
        while (item := self._queue.get()) is not _STOP:
            robot, episode_id, payload = item
            try:
                episode = self._episode(robot, episode_id)
                if isinstance(payload, list):
                    log_ground_truth(episode.rec, episode.root, payload)
                else:
                    episode.observe(payload)
            except ViewerAway:
                self.dropped += 1
            except Exception:  # one bad message never stops the view
                self.failures += 1
                log.exception("rerun: could not log %s", type(payload).__name__)

    def _finish(self, episode: EpisodeLog) -> None:
        if not episode.framed:  # never had a map: the layout without a camera
            episode.rec.send_blueprint(blueprint(episode.root), make_active=True, make_default=True)
        if self.sink.kind == "file":
            _finish(episode.rec, self._flush_s)
        else:  # a viewer that is not there makes the SDK wait seconds to give up: not on us
            threading.Thread(target=_finish, args=(episode.rec, self._flush_s), daemon=True).start()

    def _finish_live(self, episode: EpisodeLog) -> None:
        if not episode.framed:
            episode.rec.send_blueprint(blueprint(episode.root), make_active=True, make_default=True)
        if not _finish(episode.rec, self._flush_s, disconnect=False):
            self.unreachable = True
            return  # disconnecting a dead connection blocks for seconds
        episode.rec.disconnect()

    def close(self) -> Path | None:
        """Log what is queued, flush every recording; a file sink merges them into its .rrd and
        returns its path. A live sink is let go without waiting for its viewer."""
        if self._closed:
            return None
        self._closed = True
        self._queue.put(_STOP)
        self._thread.join()
        if self.sink.kind == "file":
            for episode in self.episodes.values():
                self._finish(episode)
        else:  # every recording at once, each given the short flush timeout, then let go
            finishing = [threading.Thread(target=self._finish_live, args=(e,), daemon=True)
                         for e in self.episodes.values()]
            for thread in finishing:
                thread.start()
            for thread in finishing:
                thread.join(self._flush_s + 1.0)
            if self.unreachable:
                # Else the SDK's exit hook gives every dead connection 5 s more: drop instead.
                log.warning("rerun: the viewer at %s was not reachable; what it missed is dropped", self._url)
                rr.unregister_shutdown()
        self.episodes.clear()
        if self._hub is not None:
            _finish(self._hub, self._flush_s)
        if self._parts_dir is None:
            return None
        out = Path(self.sink.target)
        try:
            parts = [p for p in self._parts if p.is_file()]
            if len(parts) == 1:
                shutil.move(parts[0], out)
            elif parts:
                merged = subprocess.run([rerun_cli(), "rrd", "merge", *map(str, parts), "-o", str(out)],
                                        capture_output=True, text=True)
                if merged.returncode != 0:
                    raise RuntimeError(f"rerun rrd merge failed: {merged.stderr.strip()[-500:]}")
        finally:
            shutil.rmtree(self._parts_dir, ignore_errors=True)
            self._parts_dir = None
        return out if out.is_file() else None


_STOP = object()


class ViewerAway(Exception):
    """The gRPC viewer is not listening: the message is dropped (counted), nothing waits."""


def _finish(rec: rr.RecordingStream, timeout_s: float, disconnect: bool = True) -> bool:
    """Flush (and disconnect) a recording; False when its sink did not take everything in time."""
    ok = True
    try:
        rec.flush(timeout_sec=timeout_s)
    except Exception as exc:  # a viewer that went away: never fatal
        log.warning("rerun flush failed: %s", exc)
        ok = False
    if disconnect:
        rec.disconnect()
    return ok
