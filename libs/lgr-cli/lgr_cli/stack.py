"""A local stack of the five services (`lgr up` as a child process) for the demo, the
services-mode benchmark and tests: start, wait until `lgr status` says all five are healthy,
stop everything on exit."""

from __future__ import annotations

import os
import random
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path


def free_port_block(count: int = 5) -> int:
    """The first of `count` consecutive free loopback ports (for `LGR_ZENOH_BASE_PORT`)."""
    rng = random.Random()
    for _ in range(200):
        base = rng.randrange(20000, 60000 - count)
        sockets: list[socket.socket] = []
        try:
            for port in range(base, base + count):
                sockets.append(socket.socket(socket.AF_INET, socket.SOCK_STREAM))
                sockets[-1].bind(("127.0.0.1", port))
            return base
        except OSError:
            continue
        finally:
            for s in sockets:
                s.close()
    raise RuntimeError("no block of free loopback ports")


def private_env(base: dict[str, str] | None = None) -> dict[str, str]:
    """An environment whose stack uses ports of its own (beside any `lgr up` already running)."""
    env = dict(os.environ if base is None else base)
    env["LGR_ZENOH_BASE_PORT"] = str(free_port_block(5))
    env["LGR_RANKER_URL"] = f"http://127.0.0.1:{free_port_block(1)}"
    return env


class LocalStack:
    """`with LocalStack(env) as stack:` runs `lgr up` until the block ends."""

    def __init__(self, env: dict[str, str] | None = None, log_path: Path | None = None,
                 ready_timeout_s: float = 180.0, args: Sequence[str] = ()) -> None:
        self.env = dict(os.environ if env is None else env)
        self.args = list(args)
        self.log_path, self.ready_timeout_s = log_path, ready_timeout_s
        self.process: subprocess.Popen | None = None
        self._log = None

    def __enter__(self) -> LocalStack:
        self._log = open(self.log_path, "w") if self.log_path else subprocess.DEVNULL
        self.process = subprocess.Popen([sys.executable, "-m", "lgr_cli", "up", *self.args], env=self.env, stdout=self._log,
                                        stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, start_new_session=True)
        try:
            self.wait_ready()
        except BaseException:
            self.stop()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def wait_ready(self) -> None:
        """Poll `lgr status` until it exits 0 (all five healthy)."""
        deadline = time.monotonic() + self.ready_timeout_s
        while time.monotonic() < deadline:
            assert self.process is not None
            if self.process.poll() is not None:
                raise RuntimeError(f"lgr up exited with code {self.process.returncode}")
            status = subprocess.run([sys.executable, "-m", "lgr_cli", "status", "--wait", "3"], env=self.env,
                                    capture_output=True, text=True)
            if status.returncode == 0:
                return
            time.sleep(1.0)
        raise TimeoutError(f"the services were not all healthy within {self.ready_timeout_s:g} s:\n{status.stdout}")

    def stop(self, timeout_s: float = 30.0) -> None:
        """SIGTERM to `lgr up`, which stops every service it supervises (as Ctrl-C does)."""
        if self.process is not None and self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        if self._log not in (None, subprocess.DEVNULL):
            self._log.close()
