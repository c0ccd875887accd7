"""MRID's HTTP API (served by the mapper, `lgr mapper --port P`; OpenAPI at `/openapi.json`):

    GET /v1/sites/{site}/objects?type=toilet[&min_confidence=0.5]   -> RecallResult (JSON)
    GET /v1/sites/{site}/qom?type=toilet&format=array|png           -> Qom (JSON; the grid as an
                                                                       EncodedArray) or an 8-bit PNG
    GET /healthz

`format=array` answers the `Qom` model as JSON: the float32 grid travels as an `EncodedArray`
(dtype, shape, zlib bytes in base64 — never a JSON number list); `format=png` answers the grid
scaled to 0–255 (row 0 = the smallest z), with its placement in headers `X-Qom-Origin-X`,
`X-Qom-Origin-Z`, `X-Qom-Resolution-M`. A bad site name or type is a 422 naming the field; a
site that knows nothing answers an empty list (objects) or a 404 (qom); with `token` set every
request needs `Authorization: Bearer <token>` (401 otherwise).
"""

from __future__ import annotations

import io
from typing import Annotated, Literal

import numpy as np
from fastapi import Depends, FastAPI, HTTPException, Query
from fastapi.responses import Response
from PIL import Image

from lgr_common.messages import Qom, QomQuery, RecallQuery, RecallResult
from lgr_common.messages.memory import SiteId
from lgr_common.rest import BearerToken, add_healthz

from lgr_mapper.mrid.database import Mrid

TypeParam = Annotated[str, Query(min_length=1, max_length=100, description='"toilet" or "Toilet"')]


def create_app(mrid: Mrid, token: str | None = None) -> FastAPI:
    app = FastAPI(title="LGR MRID", version="1", description=__doc__)

    authorised = BearerToken(token)
    add_healthz(app)

    @app.get("/v1/sites/{site}/objects", response_model=RecallResult, dependencies=[Depends(authorised)])
    async def objects(site: SiteId, type: TypeParam,
                      min_confidence: Annotated[float, Query(ge=0, le=1)] = 0.0) -> RecallResult:
        return await mrid.recall(RecallQuery(site=site, type=type, min_confidence=min_confidence))

    @app.get("/v1/sites/{site}/qom", dependencies=[Depends(authorised)],
             responses={200: {"content": {"application/json": {}, "image/png": {}}}})
    async def qom(site: SiteId, type: TypeParam, format: Literal["array", "png"] = "array") -> Response:
        answer: Qom = await mrid.qom(QomQuery(site=site, type=type))
        if answer.values is None:
            raise HTTPException(404, f"site {site!r} knows nothing about {answer.type!r} yet")
        if format == "array":
            return Response(answer.model_dump_json(), media_type="application/json")
        values = answer.values.to_numpy()
        png = io.BytesIO()
        Image.fromarray(np.clip(np.rint(values * 255), 0, 255).astype(np.uint8), mode="L").save(png, format="PNG")
        info = answer.grid_info
        return Response(png.getvalue(), media_type="image/png",
                        headers={"X-Qom-Origin-X": f"{info.origin_x:g}", "X-Qom-Origin-Z": f"{info.origin_z:g}",
                                 "X-Qom-Resolution-M": f"{info.resolution_m:g}"})

    return app
