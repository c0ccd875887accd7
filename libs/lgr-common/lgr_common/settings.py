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

A wrong setting is found before any work starts: every entry point reads its settings with
`SomeSettings.load()`, which validates the whole configuration (each field, then `check()`, where
a service builds its core's config) and raises `SettingsError` with one line naming each wrong
variable, its value and what is accepted; `lgr` prints that line and exits 2. A field whose
value is a name from a registry known only at run time (a plugin, a preset) uses `one_of`.
"""

from __future__ import annotations

import dataclasses
import re
import sys
import types
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal, TypeVar, Union, get_args, get_origin, get_type_hints

from pydantic import AfterValidator, Field, SecretStr, ValidationError, create_model, field_validator, model_validator
from pydantic_core import PydanticCustomError
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

from lgr_common.errors import SettingsError

LOCAL_ZENOH_OFFSETS: dict[str, int] = {"simulator": 0, "perception": 1, "mapper": 2, "ranker": 3, "navigator": 4}
DEFAULT_ZENOH_BASE_PORT = 7451
LOCAL_RANKER_PORT = 8751
DEFAULT_RANKER_URL = f"http://127.0.0.1:{LOCAL_RANKER_PORT}"
"""Where clients find the ranker API in local mode (`LGR_RANKER_URL`); `lgr up` serves it there."""

CsvList = Annotated[list[str], NoDecode]
S = TypeVar("S", bound="LgrSettings")


def one_of(names: Callable[[], Iterable[str]]) -> AfterValidator:
    """A field whose value must be one of `names()`, asked when it is validated (registered
    plugins, presets), so the error lists what is accepted on this installation."""

    def check(value: str) -> str:
        accepted = sorted(names())
        if value not in accepted:
            raise PydanticCustomError("one_of", "accepted values: {accepted}", {"accepted": ", ".join(accepted)})
        return value

    return AfterValidator(check)


LOG_LEVELS = ("DEBUG", "INFO", "WARNING", "ERROR", "CRITICAL")
ZENOH_ENDPOINT = r"^[a-z][a-z0-9\-]*/\S+$"
"""`<protocol>/<address>`, as Zenoh writes endpoints: `tcp/127.0.0.1:7447`, `tls/host:7447`."""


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
    log_level: Annotated[str, one_of(lambda: LOG_LEVELS)] = "INFO"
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

    @field_validator("zenoh_listen", "zenoh_connect")
    @classmethod
    def _endpoints(cls, value: list[str]) -> list[str]:
        for endpoint in value:
            if not re.match(ZENOH_ENDPOINT, endpoint):
                raise PydanticCustomError("zenoh_endpoint", "'{endpoint}' is no endpoint (accepted values: PROTOCOL"
                                          "/ADDRESS, comma-separated: tcp/127.0.0.1:7447)", {"endpoint": endpoint})
        return value

    @field_validator("redis_url", "zenoh_tls_ca", "zenoh_tls_cert", "zenoh_tls_key", "zenoh_user",
                     "zenoh_password", "zenoh_users_file", mode="before")
    @classmethod
    def _empty_is_none(cls, value: Any) -> Any:
        return None if value == "" else value

    @field_validator("redis_url")
    @classmethod
    def _redis_scheme(cls, value: str | None) -> str | None:
        if value is not None and not re.match(r"^(redis|rediss|unix)://", value):
            raise PydanticCustomError("redis_url", "accepted values: redis://HOST:PORT/DB, rediss://HOST:PORT/DB, "
                                      "unix://PATH", {})
        return value

    @field_validator("log_level", mode="before")
    @classmethod
    def _upper(cls, value: Any) -> Any:
        return value.upper() if isinstance(value, str) else value

    def check(self) -> None:
        """Validate what single fields cannot (a service builds its core's config here); raise
        ValueError naming the parameter. Runs on every construction, after the fields."""

    @model_validator(mode="after")
    def _check_whole(self) -> LgrSettings:
        self.check()
        return self

    @classmethod
    def load(cls: type[S], **values: Any) -> S:
        """These settings from the environment, validated whole; a wrong value raises
        `SettingsError` with one line naming every wrong variable, its value and what is accepted."""
        try:
            return cls(**values)
        except ValidationError as exc:
            raise SettingsError(describe_invalid(cls, exc)) from None

    def beside_endpoints(self, service: str | None) -> LgrSettings:
        """A copy for a process whose service's own local port is taken: a free loopback port,
        connected to all five local ports (its own kind's included)."""
        ports = [self.zenoh_base_port + offset for offset in LOCAL_ZENOH_OFFSETS.values()]
        return self.model_copy(update={"zenoh_listen": ["tcp/127.0.0.1:0"],
                                       "zenoh_connect": self.zenoh_connect or [local_endpoint(p) for p in ports]})

    def zenoh_endpoints(self, service: str | None) -> tuple[list[str], list[str]]:
        """(listen, connect) for a process: the service's own local defaults unless set."""
        ports = {name: self.zenoh_base_port + offset for name, offset in LOCAL_ZENOH_OFFSETS.items()}
        own = ports.get(service or "")
        listen = self.zenoh_listen or ([local_endpoint(own)] if own else ["tcp/127.0.0.1:0"])
        if self.zenoh_mode == "client":
            listen = self.zenoh_listen
        connect = self.zenoh_connect or [local_endpoint(port) for name, port in ports.items() if name != service]
        return listen, connect


def describe_invalid(cls: type[BaseSettings], exc: ValidationError) -> list[str]:
    """One line per error of a settings class: `LGR_VAR='value': what is accepted`. A model-level
    error (from `check()`) names the variables whose field names its message mentions."""
    prefix = str(cls.model_config.get("env_prefix") or "")
    parts = []
    for error in exc.errors(include_url=False):
        message = error["msg"].removeprefix("Value error, ")
        message = message[:1].lower() + message[1:]
        loc = error["loc"]
        if loc and loc[0] in cls.model_fields:
            field = str(loc[0])
            parts.append(f"{_variable(cls, prefix, field)}={_shown(cls, field, error['input'])}: {message}")
            continue
        given = error["input"] if isinstance(error["input"], dict) else {}
        named = {f: given.get(f, info.get_default(call_default_factory=True))
                 for f, info in cls.model_fields.items() if _mentions(message, f)}
        where = ", ".join(f"{_variable(cls, prefix, f)}={_shown(cls, f, value)}" for f, value in named.items())
        parts.append(f"{where}: {message}" if where else f"{prefix}* settings: {message}")
    return parts


def _variable(cls: type[BaseSettings], prefix: str, field: str) -> str:
    alias = cls.model_fields[field].validation_alias
    return alias.upper() if isinstance(alias, str) else f"{prefix}{field}".upper()


def _shown(cls: type[BaseSettings], field: str, value: Any) -> str:
    if "secret" in repr(cls.model_fields[field].annotation).lower():
        return "'***'"
    return repr(value)


def _mentions(message: str, field: str) -> bool:
    """Whether `message` names `field`, in full or without its service prefix (`mapper_resolution_m`
    is mentioned by `resolution_m must be > 0`)."""
    names = {field, field.partition("_")[2]} - {""}
    return any(re.search(rf"(?<![A-Za-z0-9_]){re.escape(name)}(?![A-Za-z0-9_])", message) for name in names)


# -- a core's config as settings, declared once ------------------------------------------------


@dataclass(frozen=True)
class CoreFields:
    """The fields of one core config dataclass as settings, so that neither a field list nor a
    default is written twice: each field `name` is the setting `{prefix}{name}` (or `rename`'s
    name), with the dataclass's own annotation (its bounds included: the cores write them as
    `Annotated[float, annotated_types.Gt(0)]`, which pydantic checks) and its own default.

    `settings_class(...)` adds them to a settings class; `build(settings)` makes the config from
    a settings object. Generic rules: a `tuple[str, ...]` field is a comma-separated list in the
    environment; an optional field (`X | None`) reads an empty variable as None. With
    `overrides=True` every setting defaults to None ("unset") and `values` leaves unset ones out,
    so the config's own value (a preset's) stays."""

    config: type
    prefix: str
    rename: Mapping[str, str] = field(default_factory=dict)
    """Field name -> setting name, where the setting's name is not `{prefix}{field}`."""
    only: tuple[str, ...] | None = None
    """The fields that are settings (None: every field not in `exclude`)."""
    exclude: tuple[str, ...] = ()
    extra: Mapping[str, tuple[Any, ...]] = field(default_factory=dict)
    """Field name -> more `Annotated` metadata for its setting (a settings-only check: `one_of`)."""
    overrides: bool = False

    def names(self) -> dict[str, str]:
        """Field name -> setting name, in the dataclass's order."""
        chosen = [f.name for f in dataclasses.fields(self.config)
                  if (self.only is None or f.name in self.only) and f.name not in self.exclude]
        return {name: self.rename.get(name, f"{self.prefix}{name}") for name in chosen}

    def settings_fields(self) -> dict[str, tuple[Any, Any]]:
        hints = get_type_hints(self.config, include_extras=True)
        defaults = {f.name: f for f in dataclasses.fields(self.config)}
        out: dict[str, tuple[Any, Any]] = {}
        for name, setting in self.names().items():
            annotation, spec = hints[name], defaults[name]
            if _is_str_tuple(annotation):
                annotation = CsvList
            if name in self.extra:
                annotation = Annotated[(annotation, *self.extra[name])]
            if self.overrides:
                out[setting] = (annotation | None, None)
            elif spec.default_factory is not dataclasses.MISSING:
                factory = spec.default_factory
                out[setting] = (annotation, Field(default_factory=(lambda f=factory: list(f())) if annotation is CsvList
                                                  else factory))
            elif annotation is CsvList:
                out[setting] = (annotation, Field(default_factory=lambda d=spec.default: list(d)))
            else:
                out[setting] = (annotation, spec.default)
        return out

    def values(self, settings: BaseSettings) -> dict[str, Any]:
        """The config's keyword arguments from `settings` (lists back to tuples)."""
        hints = get_type_hints(self.config, include_extras=True)
        out = {}
        for name, setting in self.names().items():
            value = getattr(settings, setting)
            if self.overrides and value is None:
                continue
            out[name] = tuple(value) if isinstance(value, list) and get_origin(_bare(hints[name])) is tuple else value
        return out

    def build(self, settings: BaseSettings, **more: Any) -> Any:
        """The config from `settings`; `more` gives the fields the settings do not carry as they are."""
        return self.config(**self.values(settings), **more)


def settings_class(name: str, *cores: CoreFields, base: type[S] = LgrSettings) -> type[S]:  # type: ignore[assignment]
    """A settings base class with every field of `cores` (see `CoreFields`); subclass it to add
    the service's own settings and `check()`."""
    fields_: dict[str, Any] = {}
    csv: list[str] = []
    for core in cores:
        fields_.update(core.settings_fields())
        hints = get_type_hints(core.config, include_extras=True)
        csv += [setting for name, setting in core.names().items() if _is_str_tuple(hints[name])]
    optional = [n for n, (a, _) in fields_.items() if _is_optional(a)]
    validators: dict[str, Any] = {}
    if csv:
        validators["_csv_core"] = field_validator(*csv, mode="before")(lambda cls, v: _split_csv(v))
    if optional:
        validators["_empty_core"] = field_validator(*optional, mode="before")(lambda cls, v: None if v == "" else v)
    module = sys._getframe(1).f_globals.get("__name__", __name__)
    return create_model(name, __base__=base, __module__=module,  # type: ignore[call-overload]
                        __validators__=validators, **fields_)


def _bare(annotation: Any) -> Any:
    """`annotation` without `Annotated[...]` and without `| None`."""
    if get_origin(annotation) is Annotated:
        return _bare(get_args(annotation)[0])
    if _is_optional(annotation):
        return _bare(next(a for a in get_args(annotation) if a is not type(None)))
    return annotation


def _is_optional(annotation: Any) -> bool:
    if get_origin(annotation) is Annotated:
        return _is_optional(get_args(annotation)[0])
    return get_origin(annotation) in (Union, types.UnionType) and type(None) in get_args(annotation)


def _is_str_tuple(annotation: Any) -> bool:
    bare = _bare(annotation)
    return get_origin(bare) is tuple and get_args(bare) == (str, ...)
