"""lgr_common.security: access control derived from keys.GRANTS, settings checked before Zenoh
sees them, and a router on loopback that admits only credentialed clients and lets each use
only its keys (the whole stack is in tests/deploy/test_secure_bus.py)."""

from __future__ import annotations

import asyncio
import json

import pytest
import zenoh

from lgr_cli.certs import DEFAULT_HOSTS, generate
from lgr_cli.router import refusal_of
from lgr_common import keys, security
from lgr_common.bus import Bus, open_session
from lgr_common.errors import QueryTimeout, SettingError
from lgr_common.messages import DetectionsMessage, MoveCommand, MoveResult, RobotPose, ViewsMessage
from lgr_common.settings import LgrSettings

from tests.common.factories import views_message
from tests.conftest import free_port


def allowed(acl: dict, principal: str, message: str, flow: str, key: str) -> bool:
    """Whether Zenoh's rules (as `access_control` writes them) allow it, by key inclusion."""
    rules = {rule["id"]: rule for rule in acl["rules"]}
    for policy in acl["policies"]:
        if principal not in policy["subjects"]:
            continue
        for rule in map(rules.get, policy["rules"]):
            if message in rule["messages"] and flow in rule["flows"] and any(
                    zenoh.KeyExpr(expr).includes(zenoh.KeyExpr(key)) for expr in rule["key_exprs"]):
                return True
    return False


def test_the_rules_grant_each_principal_exactly_its_keys():
    acl = security.access_control()
    assert acl["enabled"] and acl["default_permission"] == "deny"
    assert {s["id"]: s["usernames"] for s in acl["subjects"]} == {p: [p] for p in keys.GRANTS}
    robot = "robot7"
    # The simulator answers sim/*; only the navigator and the evaluator may query it.
    for command in keys.SIM_COMMANDS:
        assert allowed(acl, "simulator", "declare_queryable", "ingress", keys.sim(command))
        queriers = {p for p in keys.GRANTS if allowed(acl, p, "query", "ingress", keys.sim(command, robot))}
        assert queriers and queriers <= {"navigator", "evaluator"}, (command, queriers)
    assert {p for p in keys.GRANTS if allowed(acl, p, "query", "ingress", keys.sim("move", robot))} == {"navigator"}
    # Only perception publishes detections; only the simulator views and poses; only the mapper maps.
    for key, publisher in ((keys.detections(robot), "perception"), (keys.views(robot), "simulator"),
                           (keys.pose(robot), "simulator"), (keys.map_state(robot), "mapper")):
        assert {p for p in keys.GRANTS if allowed(acl, p, "put", "ingress", key)} == {publisher}, key
    # Only the evaluator starts episodes; nobody but each service heartbeats as itself.
    assert {p for p in keys.GRANTS if allowed(acl, p, "query", "ingress", keys.navigator("run", robot))} == {"evaluator"}
    assert not allowed(acl, "perception", "put", "ingress", keys.health("navigator", robot))
    assert not allowed(acl, "monitor", "put", "egress", keys.views(robot))  # an observer sees no camera
    # Zenoh itself accepts the section.
    zenoh.Config().insert_json5("access_control", json.dumps(acl))


def test_settings_that_cannot_work_name_the_variable(tmp_path):
    envs = generate(tmp_path / "a", list(DEFAULT_HOSTS), days=1)
    other = generate(tmp_path / "b", list(DEFAULT_HOSTS), days=1)
    ca, cert, key = (tmp_path / "a" / "ca.pem"), (tmp_path / "a" / "mapper.pem"), (tmp_path / "a" / "mapper.key")
    cases = [
        (dict(zenoh_connect=["tls/localhost:1"]), "LGR_ZENOH_TLS_CA"),
        (dict(zenoh_tls_ca=ca, zenoh_listen=["tls/127.0.0.1:1"]), "LGR_ZENOH_TLS_CERT"),
        (dict(zenoh_tls_ca=ca, zenoh_tls_cert=cert), "LGR_ZENOH_TLS_KEY"),
        (dict(zenoh_user="mapper"), "LGR_ZENOH_PASSWORD"),
        (dict(zenoh_password="x"), "LGR_ZENOH_USER"),
        (dict(zenoh_access_control=True), "LGR_ZENOH_USERS_FILE"),
        (dict(zenoh_tls_ca=tmp_path / "missing.pem"), "LGR_ZENOH_TLS_CA"),
        (dict(zenoh_tls_ca=envs["mapper"]), "LGR_ZENOH_TLS_CA"),  # not a certificate
        (dict(zenoh_tls_ca=ca, zenoh_tls_cert=cert, zenoh_tls_key=tmp_path / "a" / "navigator.key"), "LGR_ZENOH_TLS_KEY"),
        (dict(zenoh_tls_ca=ca, zenoh_tls_cert=tmp_path / "b" / "mapper.pem",
              zenoh_tls_key=tmp_path / "b" / "mapper.key"), "LGR_ZENOH_TLS_CERT"),  # another deployment's
    ]
    for values, variable in cases:
        settings = LgrSettings(zenoh_mode="client", **{"zenoh_connect": ["tcp/127.0.0.1:1"], **values})
        with pytest.raises(SettingError) as error:
            open_session(settings)
        assert error.value.variable == variable, (values, str(error.value))
    assert other  # both deployments were written
    good = LgrSettings(zenoh_tls_ca=ca, zenoh_tls_cert=cert, zenoh_tls_key=key)
    security.validate(good, [], ["tls/localhost:1"])  # a matching set passes


def test_the_default_says_it_is_the_insecure_loopback_mode():
    settings = LgrSettings()
    assert security.posture(settings, *settings.zenoh_endpoints("mapper")) == security.INSECURE
    assert "insecure loopback mode" in security.INSECURE


def test_the_router_recognises_zenohs_refusal_records():
    assert refusal_of("2026-12-15T04:40:18Z  WARN acc-0 ThreadId(05) zenoh_link_tls::unicast: "
                      "peer sent no certificates. Hint: increase the system open file limit.") == "tls"
    assert refusal_of(" WARN acc-0 zenoh_link_tls::unicast: invalid peer certificate: UnknownIssuer.") == "tls"
    assert refusal_of("DEBUG acc-0 ThreadId(05) zenoh_transport::unicast::establishment::accept: "
                      "UsrPwd extension - Recv OpenSyn. Invalid password. at usrpwd.rs:424.") == "usrpwd"
    assert refusal_of("DEBUG acc-0 zenoh_transport::unicast::establishment::accept: New transport link accepted") is None


async def test_a_router_admits_credentialed_clients_and_enforces_their_grants(tmp_path):
    envs = generate(tmp_path, list(DEFAULT_HOSTS), days=1)
    port = free_port()

    def fields(principal: str) -> dict[str, str]:
        values = (line.split("=", 1) for line in envs[principal].read_text().splitlines())
        return {k[4:].lower(): v for k, v in values}

    def settings(principal: str, **override) -> LgrSettings:
        return LgrSettings.model_validate({**fields(principal), "zenoh_mode": "client",
                                           "zenoh_connect": [f"tls/localhost:{port}"], **override})

    router = open_session(LgrSettings.model_validate({**fields("router"), "zenoh_listen": [f"tls/127.0.0.1:{port}"]}),
                          "router", mode="router")
    buses = {p: Bus.open(settings(p)) for p in ("simulator", "mapper", "perception", "navigator")}
    try:
        moves: list[str] = []

        async def move(command: MoveCommand, key: str) -> MoveResult:
            moves.append(key)
            return MoveResult(episode_id=command.episode_id)

        buses["simulator"].queryable(keys.sim("move"), MoveCommand, move)
        detections = buses["mapper"].subscribe(keys.detections(), DetectionsMessage, latest=False)
        views = buses["mapper"].subscribe(keys.views(), ViewsMessage, latest=False)
        await asyncio.sleep(0.5)
        pose = RobotPose(x=0.0, z=0.0)
        buses["perception"].publish(keys.detections("robot0"), DetectionsMessage(
            robot_id="robot0", episode_id="e", viewpoint=0, pose=pose, detector="test", views=[]))
        assert (await asyncio.wait_for(detections.get(), 5)).key == keys.detections("robot0")
        buses["perception"].publish(keys.views("robot0"), views_message()[0])  # not perception's to publish
        command = MoveCommand(episode_id="e", waypoints=[(0.0, 0.0)])
        with pytest.raises(QueryTimeout):
            await buses["perception"].query(keys.sim("move", "robot0"), command, MoveResult, timeout_s=1.0)
        with pytest.raises(asyncio.TimeoutError):
            await asyncio.wait_for(views.get(), 0.5)
        assert moves == []
        # The control: the navigator's query reaches the simulator and is answered.
        answer = await buses["navigator"].query(keys.sim("move", "robot0"), command, MoveResult, timeout_s=5.0)
        assert answer.episode_id == "e" and moves == [keys.sim("move", "robot0")]
        with pytest.raises(SettingError) as wrong:
            Bus.open(settings("perception", zenoh_password="guessed"))
        assert wrong.value.variable == "LGR_ZENOH_PASSWORD"
    finally:
        for bus in buses.values():
            bus.close()
        router.close()


async def test_a_router_certificate_for_another_name_is_named(tmp_path):
    envs = generate(tmp_path, ["zenoh"], days=1)  # the router's certificate is valid for `zenoh` only
    port = free_port()

    def fields(principal: str) -> dict[str, str]:
        return {k[4:].lower(): v for k, v in (line.split("=", 1) for line in envs[principal].read_text().splitlines())}

    router = open_session(LgrSettings.model_validate({**fields("router"), "zenoh_listen": [f"tls/127.0.0.1:{port}"]}),
                          "router", mode="router")
    try:
        with pytest.raises(SettingError) as error:
            Bus.open(LgrSettings.model_validate({**fields("monitor"), "zenoh_mode": "client",
                                                 "zenoh_connect": [f"tls/localhost:{port}"]}))
        assert error.value.variable == "LGR_ZENOH_CONNECT" and "lgr certs --host localhost" in str(error.value)
    finally:
        router.close()
