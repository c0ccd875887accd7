"""docker-compose.yml checked without a Docker engine: every command resolves to a real entry
point and options, every variable it sets is a real setting, every healthcheck targets a real
endpoint (see test_compose_live.py for the live run), ports don't clash, and the ranker workers
can scale."""

from __future__ import annotations

import importlib
import re
import subprocess
import sys
import tomllib
from functools import cache
from importlib.metadata import entry_points
from pathlib import Path

import pytest

from tests.deploy.compose_model import REPO, argv, dockerfile_command, load
from tests.eval.evaluator_image import requirements

COMPOSE = load("docker-compose.yml")
SERVICES = COMPOSE["services"]
BUILT = {name: spec for name, spec in SERVICES.items() if "build" in spec}

DOCKERFILE = REPO / "Dockerfile"
"""One Dockerfile for every image; a service's build arguments say what it carries."""
# The settings class of the service an image carries (build argument SERVICE).
SETTINGS = {
    "simulator": "lgr_simulator.settings:SimulatorSettings",
    "perception": "lgr_perception.settings:PerceptionSettings",
    "mapper": "lgr_mapper.settings:MapperSettings",
    "ranker": "lgr_ranker.settings:RankerSettings",
    "navigator": "lgr_navigator.settings:NavigatorSettings",
}
BUILTIN = {"up", "status", "router", "certs"}


def build_args(spec: dict) -> dict[str, str]:
    return {k: str(v) for k, v in spec["build"].get("args", {}).items()}


def package_of(spec: dict) -> tuple[str, type]:
    service = build_args(spec)["SERVICE"]
    module, _, name = SETTINGS[service].partition(":")
    return f"lgr-{service}", getattr(importlib.import_module(module), name)


def image_packages(spec: dict) -> set[str]:
    """The project's packages an image installs beside lgr-common and lgr-cli: its service's and
    its app's (the navigator's image is also the evaluator's)."""
    args = build_args(spec)
    app = args.get("APP")
    return {f"lgr-{args['SERVICE']}", *([Path(app).name] if app else [])}


def image_default(spec: dict, instruction: str) -> list[str]:
    """The Dockerfile's CMD (or HEALTHCHECK) as the image of `spec` runs it: its `sh -c` with the
    image's environment (IMAGE_SERVICE, IMAGE_COMMAND) expanded."""
    args = build_args(spec)
    env = {"IMAGE_SERVICE": args["SERVICE"], "IMAGE_COMMAND": args.get("COMMAND") or args["SERVICE"]}
    command = dockerfile_command(DOCKERFILE, instruction)
    assert command is not None and command[:2] == ["sh", "-c"], command
    return argv(["sh", "-c", re.sub(r'"?\$(\w+)"?', lambda m: env[m[1]], command[2])])


@cache
def lgr_help(*words: str) -> str:
    result = subprocess.run([sys.executable, "-m", "lgr_cli", *words, "--help"], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0, result.stderr
    return result.stdout


def check_lgr_command(command: list[str], packages: set[str]) -> None:
    """`lgr <sub> [<sub2>] --opt ...` is a real command of the image and takes those options."""
    assert command[0] == "lgr", command
    words = [w for w in command[1:] if not w.startswith("-")]
    sub = command[1]
    if sub not in BUILTIN:
        commands = {ep.name: ep for ep in entry_points(group="lgr.commands")}
        assert sub in commands, f"`lgr {sub}` is not a registered command"
        assert commands[sub].dist.name in packages, f"`lgr {sub}` comes from {commands[sub].dist.name}, not {packages}"
    path = [sub]
    if len(words) > 1 and re.search(rf"^\s+{{?[\w,-]*\b{re.escape(words[1])}\b", lgr_help(sub), re.M):
        path.append(words[1])
    options = lgr_help(*path)
    for option in (w for w in command if w.startswith("--")):
        assert option in options, f"`lgr {' '.join(path)}` has no option {option}"


def image_requirements(*packages: str) -> set[str]:
    """Every distribution an image pulls in: its packages and their requirements, transitively."""
    return requirements("lgr-common", "lgr-cli", *packages)


@pytest.mark.parametrize("name", sorted(BUILT))
def test_every_command_is_a_real_entry_point(name):
    spec = BUILT[name]
    packages = image_packages(spec)
    check_lgr_command(argv(spec["command"]), packages)
    check_lgr_command(image_default(spec, "CMD"), packages)
    check_lgr_command(image_default(spec, "HEALTHCHECK"), packages)


@pytest.mark.parametrize("name", sorted(BUILT))
def test_every_variable_is_a_real_setting(name):
    spec = BUILT[name]
    _, settings = package_of(spec)
    command = " ".join(argv(spec["command"]))
    for variable, value in spec.get("environment", {}).items():
        if variable.startswith("LGR_"):
            field = variable[4:].lower()
            assert field in settings.model_fields, f"{name}: {variable} is not a setting of {settings.__name__}"
            settings.model_validate({field: value})  # and its value parses
        else:
            assert f"${variable}" in command, f"{name}: {variable} is neither a setting nor used by the command"


def test_gpu_override_sets_real_ranker_settings():
    gpu = load("docker-compose.yml", "compose.gpu.yaml")["services"]
    from lgr_ranker.settings import RankerSettings

    for name in ("ranker-api", "ranker-worker"):
        environment = gpu[name]["environment"]
        assert environment["LGR_RANKER_BACKEND"] == "openai"
        for variable, value in environment.items():
            assert variable[4:].lower() in RankerSettings.model_fields, variable
        RankerSettings.model_validate({k[4:].lower(): v for k, v in environment.items()})
    assert gpu["ranker-worker"]["depends_on"]["llm"] == {"condition": "service_healthy"}
    assert gpu["ranker-worker"]["command"] == ["lgr", "ranker", "worker"]  # the base command survives


@pytest.mark.parametrize("name", sorted(BUILT))
def test_every_healthcheck_targets_a_real_endpoint(name):
    spec = BUILT[name]
    if spec["healthcheck"].get("disable"):
        assert spec["restart"] == "no", f"{name}: only a one-shot job may go without a healthcheck"
        return
    test = spec["healthcheck"]["test"]
    assert test[0] == "CMD"
    command = argv(spec["command"])
    if command == ["lgr", "router"]:
        # The router's TLS port accepts connections (its heartbeat needs credentials to read).
        port = spec["environment"]["LGR_ZENOH_LISTEN"].rsplit(":", 1)[1]
        assert test[1:3] == ["python", "-c"] and f"('127.0.0.1', {port})" in test[3]
    elif test[1] == "lgr":
        # Reads the heartbeat the container's own process publishes (live: test_compose_live).
        assert test[1:4] == ["lgr", "status", "--service"] and "--here" in test
        assert test[4] == heartbeat_name(command)
        check_lgr_command(test[1:], image_packages(spec))
    else:
        # HTTP: the path is a route of the API the command serves, on the port it serves.
        url = re.search(r"http://127\.0\.0\.1:(\d+)(/\w+)", " ".join(test)).groups()
        assert command[:3] == ["lgr", "ranker", "api"] and command[command.index("--port") + 1] == url[0]
        from lgr_ranker.api import create_app
        from lgr_ranker.settings import RankerSettings

        assert url[1] in {route.path for route in create_app(RankerSettings()).routes}


def heartbeat_name(command: list[str]) -> str:
    """The service name a command heartbeats as."""
    return {("lgr", "ranker", "api"): "ranker", ("lgr", "ranker", "worker"): "ranker-worker"}.get(
        tuple(command[:3]), command[1])


def test_one_slim_non_root_dockerfile_installs_only_the_image_s_service():
    text = DOCKERFILE.read_text()
    assert text.startswith("# ") and "FROM python:3.11-slim" in text
    assert re.search(r"^USER (?!root)\w+", text, re.M), "the image runs as root"
    assert set(re.findall(r"^COPY (\S+)", text, re.M)) == {"libs/lgr-common", "libs/lgr-cli", "services/${SERVICE}",
                                                            "apps"}
    assert 'RUN pip install ./libs/lgr-common ./libs/lgr-cli "./services/${SERVICE}${EXTRAS}" ${APP:+./$APP}' in text
    assert "HEALTHCHECK" in text and dockerfile_command(DOCKERFILE, "HEALTHCHECK")
    assert not list(REPO.glob("services/*/Dockerfile")), "one Dockerfile for all images"
    for name, spec in BUILT.items():
        args = build_args(spec)
        assert spec["build"].get("dockerfile", "Dockerfile") == "Dockerfile" and spec["build"]["context"] == "."
        assert args["SERVICE"] in SETTINGS and (REPO / "services" / args["SERVICE"] / "pyproject.toml").is_file(), name
        assert set(args) <= {"SERVICE", "COMMAND", "TORCH", "APT", "APP", "EXTRAS"}, name
        if "APP" in args:
            assert (REPO / args["APP"] / "pyproject.toml").is_file(), name
        if "EXTRAS" in args:  # "[a,b]": extras the service's pyproject declares
            declared = tomllib.loads((REPO / "services" / args["SERVICE"] / "pyproject.toml").read_text())[
                "project"].get("optional-dependencies", {})
            assert set(args["EXTRAS"].strip("[]").split(",")) <= set(declared), name


@pytest.mark.parametrize("name", ["mapper", "navigator", "simulator", "evaluator"])
def test_only_the_model_images_carry_torch(name):
    """torch is in the ranker's image (embedding and llm backends) and the perception's (the
    `learned` detector), installed there as the CPU build; nowhere else."""
    spec = BUILT[name]
    requirements = image_requirements(*image_packages(spec))
    assert "torch" not in requirements and "lgr-ranker" not in requirements and "TORCH" not in build_args(spec)
    assert "torch" in image_requirements("lgr-ranker") and "torch" in image_requirements("lgr-perception")
    assert "lgr-ranker" not in image_requirements("lgr-perception")
    assert "whl/cpu" in DOCKERFILE.read_text()
    for model in ("perception", "ranker-api", "ranker-worker"):
        assert build_args(BUILT[model])["TORCH"] == "torch==2.13.0"


def test_host_ports_do_not_clash_and_workers_can_scale():
    published = []
    for name, spec in SERVICES.items():
        for port in spec.get("ports", []):
            host, _, container = str(port).rpartition(":")
            assert host, f"{name}: publish a fixed host port or none"
            published.append(int(host))
    assert len(published) == len(set(published)), published
    worker = SERVICES["ranker-worker"]
    assert "container_name" not in worker and "ports" not in worker
    assert not any("container_name" in spec for spec in SERVICES.values())


def test_depends_on_healthy_services_have_healthchecks():
    for name, spec in SERVICES.items():
        for target, condition in spec.get("depends_on", {}).items():
            assert target in SERVICES, f"{name} depends on unknown {target}"
            if condition.get("condition") == "service_healthy":
                assert "healthcheck" in SERVICES[target], f"{name} waits for {target}, which has no healthcheck"


def principal_of(spec: dict) -> str:
    """The principal whose secrets a service loads (`env_file: [secrets/<principal>.env]`)."""
    env_file, = spec["env_file"]
    assert re.fullmatch(r"secrets/[\w-]+\.env", env_file), env_file
    return env_file.split("/")[1].removesuffix(".env")


def test_services_join_the_router_in_client_mode_with_their_own_credentials():
    from lgr_common.keys import GRANTS

    router = SERVICES["zenoh"]
    assert argv(router["command"]) == ["lgr", "router"] and principal_of(router) == "router"
    environment = router["environment"]
    assert environment["LGR_ZENOH_LISTEN"] == "tls/0.0.0.0:7447"
    assert environment["LGR_ZENOH_ACCESS_CONTROL"] == "true" and environment["LGR_ZENOH_USERS_FILE"] == "/secrets/users.txt"
    assert environment["LGR_ZENOH_TLS_CERT"] == "/secrets/router.pem"
    principals = {}
    for name, spec in BUILT.items():
        if name == "zenoh":
            continue
        environment = spec["environment"]
        assert environment["LGR_ZENOH_MODE"] == "client" and environment["LGR_ZENOH_CONNECT"] == "tls/zenoh:7447", name
        principal = principals[name] = principal_of(spec)
        assert principal in GRANTS, f"{name}: {principal} is not a principal of lgr_common.keys.GRANTS"
        assert environment["LGR_ZENOH_TLS_CA"] == "/secrets/ca.pem"
        assert environment["LGR_ZENOH_TLS_CERT"] == f"/secrets/{principal}.pem", name
        assert environment["LGR_ZENOH_TLS_KEY"] == f"/secrets/{principal}.key", name
        assert "./secrets:/secrets:ro" in spec["volumes"], name
    assert principals == {"simulator": "simulator", "perception": "perception", "mapper": "mapper",
                          "ranker-api": "ranker", "ranker-worker": "ranker", "navigator": "navigator",
                          "evaluator": "evaluator"}
    assert SERVICES["mapper"]["environment"]["LGR_RANKER_URL"] == "http://ranker-api:8751"
    assert all(SERVICES[n]["environment"]["LGR_REDIS_URL"] == "redis://redis:6379/0"
               for n in ("mapper", "ranker-api", "ranker-worker"))


def test_every_host_port_is_secure_and_no_secret_is_committed(tmp_path, monkeypatch):
    """The two published ports need credentials: the router TLS + users + access control (above),
    the ranker API its bearer token, which `lgr certs` generates into the env file compose loads;
    neither .env nor the compose file carries a password, a token or a key."""
    from lgr_cli.certs import DEFAULT_HOSTS, generate
    from lgr_ranker.cli import main as ranker_main

    published = {name for name, spec in SERVICES.items() if spec.get("ports")}
    assert published == {"zenoh", "ranker-api"}
    envs = generate(tmp_path, list(DEFAULT_HOSTS), days=1)
    for name in ("ranker-api", "mapper"):  # the API requires the token, its client sends it
        values = dict(line.split("=", 1) for line in envs[principal_of(SERVICES[name])].read_text().splitlines())
        assert len(values["LGR_RANKER_AUTH_TOKEN"]) >= 32
    committed = (REPO / ".env").read_text() + (REPO / "docker-compose.yml").read_text()
    assert not re.search(r"(PASSWORD|TOKEN|API_KEY)\s*[=:]\s*\S", committed.replace("${", "")), "a committed secret"
    assert "secrets/" in (REPO / ".gitignore").read_text() and "secrets" in (REPO / ".dockerignore").read_text()
    # Without its token the API refuses to serve beyond loopback, as compose runs it.
    monkeypatch.delenv("LGR_RANKER_AUTH_TOKEN", raising=False)
    command = argv(SERVICES["ranker-api"]["command"])
    from lgr_common.errors import SettingError

    with pytest.raises(SettingError, match="LGR_RANKER_AUTH_TOKEN"):
        ranker_main(command[2:])
