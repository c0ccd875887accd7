"""The secure deployment on loopback: `lgr certs` makes the CA, certificates and passwords,
`lgr router` (zenoh-python in router mode) serves TLS with client certificates, user/password
authentication and the access control rules derived from `lgr_common.keys.GRANTS`; the five
services join it as clients with their own credentials and run an episode of `lgr eval --mode
services`. Then: a client without credentials cannot connect, and a client holding the perception
service's credentials can neither drive the robot (`lgr/{r}/sim/move`), nor start an episode
(`lgr/{r}/navigator/run`), nor publish a fake pose: the simulator, the navigator and the mapper
never see them, while the real services carry on."""

from __future__ import annotations

import asyncio
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from lgr_cli.certs import DEFAULT_HOSTS, generate
from lgr_common import keys
from lgr_common.bus import Bus
from lgr_common.errors import QueryTimeout, SettingError
from lgr_common.messages import (
    CaptureCommand,
    CaptureResult,
    Health,
    MoveCommand,
    MoveResult,
    NavigateCommand,
    NavigateResult,
    PoseMessage,
    RobotPose,
)
from lgr_common.settings import LgrSettings

from tests.conftest import free_port

pytestmark = pytest.mark.slow
REPO = Path(__file__).resolve().parents[2]
HOUSE = REPO / "data" / "houses" / "procthor_kitchen_living_mq8.json"
LGR = [sys.executable, "-m", "lgr_cli"]
SERVICES = {"simulator": ["simulator"], "perception": ["perception"], "mapper": ["mapper"],
            "ranker": ["ranker", "api", "--host", "127.0.0.1", "--port", "{ranker_port}"], "navigator": ["navigator"]}


def read_env(path: Path) -> dict[str, str]:
    return dict(line.split("=", 1) for line in path.read_text().splitlines() if line)


def settings_of(values: dict[str, str], **override: object) -> LgrSettings:
    fields = {k[4:].lower(): v for k, v in values.items() if k.startswith("LGR_")}
    return LgrSettings.model_validate({**fields, **override})


class Deployment:
    def __init__(self, tmp: Path) -> None:
        self.secrets = tmp / "secrets"
        self.envs = generate(self.secrets, list(DEFAULT_HOSTS), days=1)
        self.endpoint = f"tls/localhost:{free_port()}"
        self.ranker_port = free_port()
        self.processes: dict[str, subprocess.Popen] = {}
        self.logs = tmp / "logs"
        self.logs.mkdir()

    def env(self, principal: str) -> dict[str, str]:
        """The process environment of a principal, as a container would have it."""
        base = {k: v for k, v in os.environ.items() if not k.startswith("LGR_")}
        return {**base, **read_env(self.envs[principal]), "LGR_ZENOH_MODE": "client",
                "LGR_ZENOH_CONNECT": self.endpoint, "LGR_RANKER_URL": f"http://127.0.0.1:{self.ranker_port}",
                "LGR_HEARTBEAT_S": "0.5"}

    def settings(self, principal: str, **override: object) -> LgrSettings:
        return settings_of(self.env(principal), **override)

    def start(self, name: str, argv: list[str], env: dict[str, str]) -> None:
        log = open(self.logs / f"{name}.log", "w")
        self.processes[name] = subprocess.Popen(LGR + argv, env=env, stdout=log, stderr=subprocess.STDOUT)

    def start_all(self) -> None:
        base = {k: v for k, v in os.environ.items() if not k.startswith("LGR_")}
        router_env = {**base, **read_env(self.envs["router"]), "LGR_ZENOH_LISTEN": self.endpoint.replace("localhost", "127.0.0.1"),
                      "LGR_HEARTBEAT_S": "0.5"}
        self.start("router", ["router"], router_env)
        deadline = time.monotonic() + 30
        while "zenoh: secure mode" not in (self.logs / "router.log").read_text():
            assert self.processes["router"].poll() is None, (self.logs / "router.log").read_text()
            assert time.monotonic() < deadline, "the router did not start"
            time.sleep(0.1)
        for name, argv in SERVICES.items():
            self.start(name, [part.format(ranker_port=self.ranker_port) for part in argv], self.env(name))

    def log(self, name: str) -> str:
        return (self.logs / f"{name}.log").read_text()

    def stop(self) -> None:
        for process in self.processes.values():
            process.terminate()
        for process in self.processes.values():
            try:
                process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()


class Heartbeats:
    """Every service's newest heartbeat, read with the `monitor` principal's credentials."""

    def __init__(self, bus: Bus) -> None:
        self.latest: dict[str, Health] = {}
        self._subscription = bus.subscribe(keys.health("*", "*"), Health, latest=False, capacity=4096)
        self._task = asyncio.create_task(self._collect())

    async def _collect(self) -> None:
        async for received in self._subscription:
            self.latest[received.message.service] = received.message

    def counter(self, service: str, name: str, **labels: str) -> float:
        beat = self.latest.get(service)
        if beat is None:
            return 0.0
        wanted = name + ("{" + ",".join(f'{k}="{v}"' for k, v in sorted(labels.items())) + "}" if labels else "")
        return sum(v for k, v in beat.counters.items() if k == wanted or (not labels and k.split("{")[0] == name))

    def fresh(self, services) -> bool:
        now = time.time()
        return all(s in self.latest and self.latest[s].status == "ok" and now - self.latest[s].time < 2.0
                   for s in services)

    async def until(self, predicate, what: str, timeout_s: float = 180.0) -> None:
        deadline = time.monotonic() + timeout_s
        while not predicate():
            assert time.monotonic() < deadline, f"timed out waiting for {what}: " + ", ".join(
                f"{s} {b.status} {time.time() - b.time:.1f}s ago {b.detail}" for s, b in sorted(self.latest.items()))
            await asyncio.sleep(0.2)


async def test_only_credentialed_services_use_their_keys(tmp_path):
    deployment = Deployment(tmp_path)
    deployment.start_all()
    monitor = Bus.open(deployment.settings("monitor"))
    beats = Heartbeats(monitor)
    try:
        await beats.until(lambda: beats.fresh(["router", *keys.SERVICES]), "the router and five healthy services", 90)
        assert "secure mode: TLS with client certificate, user perception" in deployment.log("perception")

        # One episode through the services, driven with the evaluator's credentials.
        out = tmp_path / "out"
        evaluation = await asyncio.create_subprocess_exec(
            *LGR, "eval", "--mode", "services", "--house", str(HOUSE), "--episodes", "1", "--policies", "nearest",
            "--seed", "0", "--out", str(out), "--pictures", "0", env=deployment.env("evaluator"),
            stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.STDOUT)
        output, _ = await asyncio.wait_for(evaluation.communicate(), 600)
        assert evaluation.returncode == 0, output.decode(errors="replace")[-3000:]
        episode, = json.loads((out / "results.json").read_text())["episodes"]
        assert not episode.get("error") and episode["viewpoints"] >= 1, episode
        await asyncio.sleep(1.5)  # the next heartbeats carry the episode's counters
        assert beats.counter("mapper", "ranker_requests") > 0 and beats.counter("mapper", "ranker_failures") == 0

        # No credentials: the router refuses the session, and the error names the setting.
        refused_before = beats.counter("router", "router_refused")
        bare = deployment.settings("monitor", zenoh_tls_cert=None, zenoh_tls_key=None, zenoh_user=None,
                                   zenoh_password=None)
        with pytest.raises(SettingError) as no_certificate:
            Bus.open(bare)
        assert no_certificate.value.variable == "LGR_ZENOH_TLS_CERT"
        with pytest.raises(SettingError) as no_password:
            Bus.open(deployment.settings("monitor", zenoh_user=None, zenoh_password=None))
        assert no_password.value.variable == "LGR_ZENOH_USER"
        with pytest.raises(SettingError) as wrong_password:
            Bus.open(deployment.settings("perception", zenoh_password="guessed"))
        assert wrong_password.value.variable == "LGR_ZENOH_PASSWORD"
        await beats.until(lambda: beats.counter("router", "router_refused", reason="tls") >= 1
                          and beats.counter("router", "router_refused", reason="usrpwd") >= 2, "refusals counted")
        assert beats.counter("router", "router_refused") >= refused_before + 3

        # The perception service's credentials: a session, but no command reaches the robot.
        moves = beats.counter("simulator", "sim_commands", command="move")
        captures = beats.counter("simulator", "sim_commands", command="capture")
        runs = beats.counter("navigator", "bus_queries") + beats.counter("navigator", "bus_invalid")
        poses = (beats.counter("mapper", "bus_received", key_expr=keys.pose())
                 + beats.counter("mapper", "bus_invalid", key_expr=keys.pose()))
        assert poses > 0  # the simulator's poses reach the mapper
        rogue = Bus.open(deployment.settings("perception"))
        try:
            rogue.publish(keys.pose("eval0"), PoseMessage(robot_id="eval0", episode_id=episode["episode"],
                                                          pose=RobotPose(x=0.0, z=0.0)))  # a fake pose
            move = MoveCommand(episode_id=episode["episode"], waypoints=[(0.0, 0.0)])
            rogue.publish(keys.sim("move", "eval0"), move)
            with pytest.raises(QueryTimeout):
                await rogue.query(keys.sim("move", "eval0"), move, MoveResult, timeout_s=2.0)
            with pytest.raises(QueryTimeout):
                await rogue.query(keys.navigator("run", "eval0"),
                                  NavigateCommand(episode_id="rogue", target="toilet", policy="random"), NavigateResult, timeout_s=2.0)
        finally:
            rogue.close()
        # The same queries with the navigator's and the evaluator's credentials are answered.
        navigator = Bus.open(deployment.settings("navigator"))
        try:
            answer = await navigator.query(keys.sim("capture", "eval0"), CaptureCommand(episode_id="none", viewpoint=0),
                                           CaptureResult, timeout_s=10.0)
            assert answer.error is not None  # answered (no such episode), not silently dropped
        finally:
            navigator.close()
        await asyncio.sleep(1.5)
        assert beats.counter("simulator", "sim_commands", command="move") == moves  # the robot did not move
        assert beats.counter("simulator", "sim_commands", command="capture") == captures + 1
        assert beats.counter("navigator", "bus_queries") + beats.counter("navigator", "bus_invalid") == runs
        assert (beats.counter("mapper", "bus_received", key_expr=keys.pose())
                + beats.counter("mapper", "bus_invalid", key_expr=keys.pose())) == poses  # no fake pose arrived
        assert beats.fresh(["router", *keys.SERVICES])  # the real services carry on
        assert all(p.poll() is None for p in deployment.processes.values())
    finally:
        monitor.close()
        deployment.stop()
