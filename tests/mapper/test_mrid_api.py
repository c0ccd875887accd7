"""MRID's HTTP API over the ASGI app (httpx's ASGITransport: the real FastAPI stack, no socket)."""

from __future__ import annotations

import io

import httpx
import numpy as np
from PIL import Image

from lgr_common.messages import Qom, RecallResult
from lgr_common.store import MemoryStore
from mapper_scenes import Box, detections_message, room, views_message

from lgr_mapper.mrid import Mrid
from lgr_mapper.mrid.api import create_app
from lgr_mapper.mrid.memory import observation_of

TOILET = Box(2.8, 3.3, 0.0, 0.8, 1.8, 2.3)


async def remembering() -> Mrid:
    mrid = Mrid(MemoryStore())
    views = views_message(room(6, 4) + [TOILET], 1.0, 2.0)
    detections = detections_message(views, {2: [("toilet", (2.8, 0.5, 2.05))]})
    await mrid.observe("house-a", views, detections, time=0.0)
    return mrid


def client(app) -> httpx.AsyncClient:
    return httpx.AsyncClient(transport=httpx.ASGITransport(app=app), base_url="http://mrid")


async def test_objects_and_qom_as_array_and_png():
    async with client(create_app(await remembering())) as http:
        answer = await http.get("/v1/sites/house-a/objects", params={"type": "toilet"})
        assert answer.status_code == 200
        recall = RecallResult.model_validate(answer.json())
        assert [o.label for o in recall.objects] == ["toilet"] and recall.confident
        assert (await http.get("/v1/sites/house-a/objects", params={"type": "bed"})).json()["objects"] == []
        array = await http.get("/v1/sites/house-a/qom", params={"type": "toilet"})
        qom = Qom.model_validate(array.json())
        grid = qom.values.to_numpy()
        assert grid.shape == (qom.grid_info.rows, qom.grid_info.cols) and 0 < grid.max() <= 1
        png = await http.get("/v1/sites/house-a/qom", params={"type": "toilet", "format": "png"})
        assert png.headers["content-type"] == "image/png"
        image = np.asarray(Image.open(io.BytesIO(png.content)))
        assert image.shape == grid.shape and image.max() == round(grid.max() * 255)
        assert float(png.headers["X-Qom-Resolution-M"]) == qom.grid_info.resolution_m
        assert (await http.get("/openapi.json")).status_code == 200


async def test_bad_requests_get_clear_errors():
    async with client(create_app(await remembering(), token="s3cret")) as http:
        assert (await http.get("/v1/sites/house-a/objects", params={"type": "toilet"})).status_code == 401
        auth = {"Authorization": "Bearer s3cret"}
        missing = await http.get("/v1/sites/house-a/objects", headers=auth)
        assert missing.status_code == 422 and "type" in missing.text
        bad_site = await http.get("/v1/sites/a%20b/objects", params={"type": "toilet"}, headers=auth)
        assert bad_site.status_code == 422 and "site" in bad_site.text
        bad_format = await http.get("/v1/sites/house-a/qom", params={"type": "toilet", "format": "gif"}, headers=auth)
        assert bad_format.status_code == 422
        unknown = await http.get("/v1/sites/house-z/qom", params={"type": "toilet"}, headers=auth)
        assert unknown.status_code == 404
        assert (await http.get("/healthz")).status_code == 200
