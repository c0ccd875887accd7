"""MRID, the mobile robot image database (the paper's §III-A): a per-site memory of where objects
were seen, shared by every robot of the site, and the query-based occupancy map (QOM) of a query.

A *site* is one house's world frame: every robot that works there reports poses in it, so what
one robot recorded tells another where to look (knowledge transfer). The mapper owns the memory
(it hears every robot's views and detections); these models are its public faces:

    lgr/{r}/mapper/recall   RecallQuery   -> RecallResult    what MRID remembers of a type at a site
    lgr/{r}/mapper/absent   AbsenceReport -> RecallResult    "I looked there and it was not there"
    lgr/{r}/mapper/qom      QomQuery      -> Qom             the QOM of a type over the site
    GET /v1/sites/{site}/objects?type=…   GET /v1/sites/{site}/qom?type=…&format=png|array
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from lgr_common.messages.base import EncodedArray, Message, Model
from lgr_common.messages.mapping import GridInfo
from lgr_common.messages.sensing import Finite

SiteId = Annotated[str, Field(min_length=1, max_length=200, pattern=r"^[A-Za-z0-9_.:\-]+$")]
"""A site name: letters, digits and `_ . : -` (it appears in Redis keys and URL paths)."""
FoundBy = Literal["memory", "lgr"]
"""Which search found the target: MRID's map-based search, or LGR's mapless one."""


class RememberedView(Model):
    """One viewpoint an object was seen from: who, when, where the camera stood, which view."""

    robot_id: str
    episode_id: str
    viewpoint: Annotated[int, Field(ge=0)]
    view: Annotated[int, Field(ge=0)]
    camera_xz: tuple[Finite, Finite]


class RememberedObject(Model):
    """One item of a site's memory."""

    id: Annotated[int, Field(ge=0)]
    label: str
    """Plain-words type ("toilet"), as the detector names it."""
    position: tuple[Finite, Finite, Finite]
    """Running mean of the detections fused into it (x, y, z)."""
    extent_m: Annotated[float, Field(ge=0)]
    """Horizontal radius of the place it was seen in (spread of its detections, at least the
    configured minimum)."""
    first_seen: Finite
    last_seen: Finite
    """The recording clock (seconds; the evaluation uses a logical clock)."""
    seen: Annotated[int, Field(ge=1)]
    """Viewpoints that detected it."""
    missed: Annotated[int, Field(ge=0)]
    """Viewpoints that looked at its place and did not detect it (negative observations)."""
    evidence: Finite
    """Log-odds that it is still there: + per sighting, - per negative observation."""
    confidence: Annotated[float, Field(ge=0, le=1)]
    """sigmoid(evidence)."""
    views: list[RememberedView] = Field(default_factory=list)
    """The latest viewpoints it was seen from (a bounded list, newest last)."""


class RecallQuery(Message):
    site: SiteId
    type: Annotated[str, Field(min_length=1, max_length=100)]
    """A plain-words label ("toilet") or a ProcTHOR type ("Toilet")."""
    min_confidence: Annotated[float, Field(ge=0, le=1)] = 0.0


class RecallResult(Message):
    site: str
    type: str
    objects: list[RememberedObject] = Field(default_factory=list)
    """Most confident first."""
    confident: bool = False
    """Whether the best item reaches the memory's `confident_at`: a map-based search is worth it."""


class AbsenceReport(Message):
    """A robot went to a remembered object's place to verify it and did not find it there."""

    site: SiteId
    type: Annotated[str, Field(min_length=1, max_length=100)]
    object_id: Annotated[int, Field(ge=0)]
    robot_id: str
    episode_id: str
    viewpoint: Annotated[int, Field(ge=0)]
    """The viewpoint that looked: one negative observation per viewpoint at most."""


class QomQuery(Message):
    site: SiteId
    type: Annotated[str, Field(min_length=1, max_length=100)]


class Qom(Message):
    """The query-based occupancy map of a type over the site: per cell, how likely the object is
    there (memory where it has evidence, LGR's fused ranking score scaled below elsewhere)."""

    site: str
    type: str
    grid_info: GridInfo
    values: EncodedArray | None = None
    """(rows, cols) float32 in [0, 1]; None when the site has nothing to say."""
    sources: dict[str, int] = Field(default_factory=dict)
    """Cells by source: `memory`, `lgr`, `none`."""
