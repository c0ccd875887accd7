"""Settings: one pydantic-settings class per service, all read from `LGR_*` environment variables.

`LgrSettings` holds what every process shares; each service subclasses it (`SimulatorSettings`
in `lgr_simulator.settings`, …). Lists read from the environment are comma-separated.

Local defaults (no Docker, no router): every service listens on its own loopback port,
`LGR_ZENOH_BASE_PORT` (7451) plus its offset in `LOCAL_ZENOH_OFFSETS`, and connects to the
others; any other process (`lgr status`, `lgr eval`) listens on a random loopback port and
connects to all five. `LGR_ZENOH_LISTEN` and `LGR_ZENOH_CONNECT` replace those defaults (for
example `tcp/10.0.0.5:7447` to reach a router).

That local default is the insecure loopback mode: no TLS, no authentication, for one machine.
The secure mode (docker-compose.yml, a robot joining over a network) sets the `LGR_ZENOH_TLS_*`
and `LGR_ZENOH_USER`/`LGR_ZENOH_PASSWORD` settings below, which `lgr certs` generates
(`lgr_common.security` turns them into Zenoh's own TLS, user/password and access control).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import Field, SecretStr, field_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

LOCAL_ZENOH_OFFSETS: dict[str, int] = {"simulator": 0, "perception": 1, "mapper": 2, "ranker": 3, "navigator": 4}
DEFAULT_ZENOH_BASE_PORT = 7451
LOCAL_RANKER_PORT = 8751
DEFAULT_RANKER_URL = f"http://127.0.0.1:{LOCAL_RANKER_PORT}"
"""Where clients find the ranker API in local mode (`LGR_RANKER_URL`); `lgr up` serves it there."""

CsvList = Annotated[list[str], NoDecode]


def _split_csv(value: Any) -> Any:
    if isinstance(value, str):
        return [part.strip() for part in value.split(",") if part.strip()]
    return value


def local_endpoint(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"


class LgrSettings(BaseSettings):
    """What every LGR process reads from the environment."""

    model_config = SettingsConfigDict(env_prefix="LGR_", extra="ignore", validate_default=True)

    robot_id: Annotated[str, Field(min_length=1, pattern=r"^[A-Za-z0-9_\-]+$")] = "robot0"
    zenoh_mode: Literal["peer", "client"] = "peer"
    zenoh_listen: CsvList = Field(default_factory=list)
    zenoh_connect: CsvList = Field(default_factory=list)
    zenoh_multicast: bool = False
    zenoh_base_port: Annotated[int, Field(ge=1, le=65530)] = DEFAULT_ZENOH_BASE_PORT
    redis_url: str | None = None
    """Unset: in-memory (the embedded default)."""
    log_level: str = "INFO"
    log_format: Literal["text", "json"] = "text"
    heartbeat_s: Annotated[float, Field(gt=0)] = 1.0
    # -- Zenoh security (unset: the insecure loopback mode) ----------------------------------
    zenoh_tls_ca: Path | None = None
    """The CA certificate (PEM) that signed every certificate of the deployment; required by
    any `tls/` endpoint."""
    zenoh_tls_cert: Path | None = None
    """This process's certificate (PEM): served when it listens on `tls/`, presented to the
    router when it connects (mutual TLS)."""
    zenoh_tls_key: Path | None = None
    """The private key (PEM) of `zenoh_tls_cert`."""
    zenoh_user: str | None = None
    """This process's Zenoh user name: one of the principals of `lgr_common.keys.GRANTS`."""
    zenoh_password: SecretStr | None = None
    zenoh_users_file: Path | None = None
    """A process that accepts sessions (`lgr router`): the `user:password` lines it admits."""
    zenoh_access_control: bool = False
    """A process that accepts sessions: allow each user only the keys `keys.GRANTS` gives it."""

    @field_validator("zenoh_listen", "zenoh_connect", mode="before")
    @classmethod
    def _csv(cls, value: Any) -> Any:
        return _split_csv(value)

    @field_validator("redis_url", "zenoh_tls_ca", "zenoh_tls_cert", "zenoh_tls_key", "zenoh_user",
                     "zenoh_password", "zenoh_users_file", mode="before")
    @classmethod
    def _empty_is_none(cls, value: Any) -> Any:
        return None if value == "" else value

    def zenoh_endpoints(self, service: str | None) -> tuple[list[str], list[str]]:
        """(listen, connect) for a process: the service's own local defaults unless set."""
        ports = {name: self.zenoh_base_port + offset for name, offset in LOCAL_ZENOH_OFFSETS.items()}
        own = ports.get(service or "")
        listen = self.zenoh_listen or ([local_endpoint(own)] if own else ["tcp/127.0.0.1:0"])
        if self.zenoh_mode == "client":
            listen = self.zenoh_listen
        connect = self.zenoh_connect or [local_endpoint(port) for name, port in ports.items() if name != service]
        return listen, connect
