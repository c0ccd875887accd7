"""The compose topology on loopback, without Docker: the secrets of `lgr certs`, the router
(`lgr router`: TLS, users, access control) and every service started with its compose command,
env_file and environment (client mode through the router, each with its own credentials), and
each compose healthcheck run as the container would run it: all must pass."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from lgr_cli.certs import DEFAULT_HOSTS, generate

from tests.conftest import free_port
from tests.deploy.compose_model import argv, dotenv, load

SERVICES = load("docker-compose.yml")["services"]
def runnable(command: list[str]) -> list[str]:
    """The container's `lgr ...` / `python ...` with this test's interpreter (no PATH needed)."""
    if command[0] == "lgr":
        return [sys.executable, "-m", "lgr_cli", *command[1:]]
    if command[0] == "python":
        return [sys.executable, *command[1:]]
    return command


RUNNING = ("zenoh", "simulator", "perception", "mapper", "ranker-api", "ranker-worker", "navigator")


class Local:
    """Compose addresses and paths as seen from this machine."""

    def __init__(self, secrets: Path, redis_url: str) -> None:
        self.secrets, self.redis_url = secrets, redis_url
        self.zenoh_port, self.ranker_port = free_port(), free_port()

    def __call__(self, value: str) -> str:
        return (value.replace("tls/zenoh:7447", f"tls/localhost:{self.zenoh_port}")
                .replace("tls/0.0.0.0:7447", f"tls/127.0.0.1:{self.zenoh_port}")
                .replace("127.0.0.1', 7447", f"127.0.0.1', {self.zenoh_port}")
                .replace("/secrets/", f"{self.secrets}/").replace("redis://redis:6379/0", self.redis_url)
                .replace("http://ranker-api:8751", f"http://127.0.0.1:{self.ranker_port}")
                .replace("127.0.0.1:8751", f"127.0.0.1:{self.ranker_port}").replace("8751", str(self.ranker_port)))

    def env(self, spec: dict) -> dict[str, str]:
        """The container's environment: its env_file (from `lgr certs`), then `environment`."""
        env = {k: v for k, v in os.environ.items() if not k.startswith("LGR_")}
        for env_file in spec.get("env_file", []):
            env.update(dotenv(self.secrets.parent / env_file))
        env.update({k: self(str(v)) for k, v in spec["environment"].items()})
        return env


@pytest.mark.slow
def test_every_compose_healthcheck_passes_against_its_service(redis_server, tmp_path):
    generate(tmp_path / "secrets", list(DEFAULT_HOSTS), days=1)
    local = Local(tmp_path / "secrets", redis_server)
    processes: dict[str, subprocess.Popen] = {}
    try:
        for name in RUNNING:
            spec = SERVICES[name]
            command = [local(part) for part in argv(spec["command"])]
            processes[name] = subprocess.Popen(runnable(command), env=local.env(spec), stdout=subprocess.DEVNULL,
                                               stderr=subprocess.STDOUT)
            if name == "zenoh":  # clients exit when no router answers: compose waits on its healthcheck
                deadline = time.monotonic() + 30
                while socket.socket().connect_ex(("127.0.0.1", local.zenoh_port)) != 0:
                    assert time.monotonic() < deadline and processes[name].poll() is None, "the router did not start"
                    time.sleep(0.1)
        failures = {}
        for name in RUNNING:
            spec = SERVICES[name]
            env = local.env(spec)
            check = [local(part) for part in spec["healthcheck"]["test"][1:]]
            deadline = time.monotonic() + 120
            while True:
                result = subprocess.run(runnable(check), env=env, capture_output=True, text=True, timeout=60)
                if result.returncode == 0:
                    break
                assert processes[name].poll() is None, f"{name} exited with {processes[name].returncode}"
                if time.monotonic() > deadline:
                    failures[name] = result.stdout + result.stderr
                    break
                time.sleep(1)
        assert not failures, failures
    finally:
        for process in processes.values():
            process.terminate()
        for process in processes.values():
            try:
                process.wait(timeout=30)
            except subprocess.TimeoutExpired:
                process.kill()
    assert all(process.returncode == 0 for process in processes.values()), {
        name: process.returncode for name, process in processes.items()}
