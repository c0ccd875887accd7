"""Configuration of the mapper service (environment, prefix `LGR_`).

Every field of the core's `MapperConfig` is `LGR_MAPPER_<FIELD>` here, with the same default
(read from `MapperConfig` itself, so there is one place per default); the rest configure the
service around the core.
"""

from __future__ import annotations

from dataclasses import fields
from typing import Annotated, Literal

from pydantic import Field, SecretStr, field_validator
from pydantic_settings import NoDecode

from lgr_common.settings import LOCAL_RANKER_PORT, LgrSettings

from lgr_mapper.config import Aggregation, Fusion, MapperConfig
from lgr_mapper.mrid.memory import MridConfig

_D = MapperConfig()
_M = MridConfig()


class MapperSettings(LgrSettings):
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
    mapper_mrid_hit: Annotated[float, Field(gt=0)] = _M.hit
    mapper_mrid_miss: Annotated[float, Field(lt=0)] = _M.miss
    mapper_mrid_absent: Annotated[float, Field(lt=0)] = _M.absent
    mapper_mrid_max_evidence: Annotated[float, Field(gt=0)] = _M.max_evidence
    mapper_mrid_remove_below: float = _M.remove_below
    mapper_mrid_confident_at: Annotated[float, Field(gt=0, lt=1)] = _M.confident_at
    mapper_mrid_merge_m: Annotated[float, Field(gt=0)] = _M.merge_m
    mapper_mrid_negative_range_m: Annotated[float, Field(gt=0)] = _M.negative_range_m
    mapper_mrid_occlusion_margin_m: Annotated[float, Field(ge=0)] = _M.occlusion_margin_m
    mapper_mrid_min_score: Annotated[float, Field(ge=0, le=1)] = _M.min_score
    mapper_mrid_site_map: bool = _M.site_map
    mapper_mrid_site_map_max_cells: Annotated[int, Field(ge=1)] = _M.site_map_max_cells

    mapper_resolution_m: float = _D.resolution_m
    mapper_obstacle_min_height_m: float = _D.obstacle_min_height_m
    mapper_obstacle_max_height_m: float = _D.obstacle_max_height_m
    mapper_max_range_m: float = _D.max_range_m
    mapper_row_stride: int = _D.row_stride
    mapper_logodds_hit: float = _D.logodds_hit
    mapper_logodds_miss: float = _D.logodds_miss
    mapper_logodds_min: float = _D.logodds_min
    mapper_logodds_max: float = _D.logodds_max
    mapper_occupied_threshold: float = _D.occupied_threshold
    mapper_free_threshold: float = _D.free_threshold
    mapper_grow_margin_m: float = _D.grow_margin_m
    mapper_robot_radius_m: float = _D.robot_radius_m
    mapper_bump_radius_m: float = _D.bump_radius_m
    mapper_min_frontier_cells: int = _D.min_frontier_cells
    mapper_frontier_match_radius_m: float = _D.frontier_match_radius_m
    mapper_reach_radius_m: float = _D.reach_radius_m
    mapper_suppress_radius_m: float = _D.suppress_radius_m
    mapper_list_query_max_frontiers: int = _D.list_query_max_frontiers
    mapper_list_objects_k: int = _D.list_objects_k
    mapper_list_objects_radius_m: float = _D.list_objects_radius_m
    mapper_view_objects_range_m: float | None = _D.view_objects_range_m
    mapper_rrf_k: float = _D.rrf_k
    mapper_sector_deg: float = _D.sector_deg
    mapper_score_range_m: float = _D.score_range_m
    mapper_score_aggregation: Aggregation = _D.score_aggregation
    mapper_score_fusion: Fusion = _D.score_fusion
    mapper_score_decay: float = _D.score_decay
    mapper_room_categories: Annotated[list[str], NoDecode] = Field(default_factory=lambda: list(_D.room_categories))
    mapper_prompt_style: Literal["paper", "compact"] | None = _D.prompt_style
    mapper_object_merge_m: float = _D.object_merge_m
    mapper_min_detection_score: float = _D.min_detection_score

    @field_validator("mapper_room_categories", mode="before")
    @classmethod
    def _csv_rooms(cls, value: object) -> object:
        if isinstance(value, str):
            return [part.strip() for part in value.split(",") if part.strip()]
        return value

    @field_validator("ranker_auth_token", "mapper_prompt_style", "mapper_view_objects_range_m", "mapper_http_port",
                     "mapper_http_token", "mapper_mrid_ttl_s", mode="before")
    @classmethod
    def _empty_is_none(cls, value: object) -> object:
        return None if value == "" else value

    def check(self) -> None:
        self.mapper_config()
        self.mrid_config()

    def mrid_config(self) -> MridConfig:
        """MRID's rules from these settings (raises ValueError on inconsistent values)."""
        return MridConfig(**{f.name: getattr(self, f"mapper_mrid_{f.name}") for f in fields(MridConfig)
                             if hasattr(self, f"mapper_mrid_{f.name}")})

    def mapper_config(self) -> MapperConfig:
        """The core's config from these settings (raises ValueError on inconsistent values)."""
        return MapperConfig(**{f.name: getattr(self, f"mapper_{f.name}") for f in fields(MapperConfig)})
