"""Configuration of the mapper service (environment, prefix `LGR_`).

Every field of the core's `MapperConfig` is `LGR_MAPPER_<FIELD>` here and MRID's rules
(`MridConfig`) are `LGR_MAPPER_MRID_<FIELD>`, with the dataclasses' own defaults and bounds
(`lgr_common.settings.CoreFields`: one place per default; a list such as
`LGR_MAPPER_ROOM_CATEGORIES` is comma-separated); the rest configure the service around the core.
"""

from __future__ import annotations

from typing import Annotated

from pydantic import Field, SecretStr, field_validator

from lgr_common.settings import LOCAL_RANKER_PORT, CoreFields, settings_class

from lgr_mapper.config import MapperConfig
from lgr_mapper.mrid.memory import MridConfig

CORE = CoreFields(MapperConfig, prefix="mapper_")
MRID = CoreFields(MridConfig, prefix="mapper_mrid_", exclude=("min_extent_m", "max_views"))


class MapperSettings(settings_class("MapperCoreSettings", CORE, MRID)):
    ranker_url: str = f"http://127.0.0.1:{LOCAL_RANKER_PORT}"
    ranker_auth_token: SecretStr | None = None
    """The ranker API's bearer token (`LGR_RANKER_AUTH_TOKEN`), sent when set; a secret (never in
    a repr, a log line or a settings dump)."""
    mapper_ranker_timeout_s: Annotated[float, Field(gt=0)] = 30.0
    """A ranking request that takes longer is given up: the viewpoint is scored neutrally."""
    mapper_detections_timeout_s: Annotated[float, Field(gt=0)] = 10.0
    """How long views wait for their detections before they are integrated without them."""
    mapper_snapshot_ttl_s: Annotated[float, Field(gt=0)] = 24 * 3600.0
    """How long a persisted snapshot lives in Redis."""

    # MRID (the site memory, `lgr_mapper.mrid`): its HTTP API and its rules.
    mapper_http_host: str = "127.0.0.1"
    mapper_http_port: Annotated[int, Field(ge=0, le=65535)] | None = None
    """MRID's HTTP API (`GET /v1/sites/...`) on this port (`lgr mapper --port` overrides); unset:
    no HTTP (robots reach MRID over Zenoh either way)."""
    mapper_http_token: SecretStr | None = None
    """Bearer token the HTTP API requires when set (required to serve beyond loopback); a secret."""
    mapper_mrid_ttl_s: Annotated[float, Field(gt=0)] | None = None
    """Lifetime of a site's record in Redis (unset: kept)."""

    @field_validator("ranker_auth_token", "mapper_http_port",
                     "mapper_http_token", "mapper_mrid_ttl_s", mode="before")
    @classmethod
    def _empty_is_none(cls, value: object) -> object:
        return None if value == "" else value

    def check(self) -> None:
        self.mapper_config()
        self.mrid_config()

    def mrid_config(self) -> MridConfig:
        """MRID's rules from these settings (raises ValueError on inconsistent values)."""
        return MRID.build(self)

    def mapper_config(self) -> MapperConfig:
        """The core's config from these settings (raises ValueError on inconsistent values)."""
        return CORE.build(self)
