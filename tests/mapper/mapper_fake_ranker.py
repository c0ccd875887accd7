"""A real HTTP server on a free loopback port that speaks the ranker's contract (POST /v2/rank,
and /v1/rank without `knowledge`; `old=True`: /v1/rank only, a ranker of before /v2), for
testing the mapper's client and degraded mode without the ranker service.

Its ranking is deterministic and readable: candidates with more objects first (ties by id), or
the order set in `forced`; its `knowledge` is `knowledge` when set, else the ranking's
normalised reciprocal ranks. `mode` switches it to failures: "error" (503), "slow" (answers after
`delay_s`), "garbage" (200 with a body that is no RankResponse).
"""

from __future__ import annotations

import json
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

from lgr_common.messages import RankRequest, RankResponse, rank_distribution, reciprocal_rank


class FakeRanker:
    def __init__(self, token: str | None = None, old: bool = False) -> None:
        self.token = token
        self.paths = ("/v1/rank",) if old else ("/v1/rank", "/v2/rank")
        self.knowledge: dict[str, float] | None = None
        self.mode = "ok"
        self.delay_s = 2.0
        self.forced: list[str] | None = None
        self.requests: list[RankRequest] = []
        self.auth_headers: list[str | None] = []
        fake = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args: object) -> None:  # keep test output clean
                pass

            def do_POST(self) -> None:  # noqa: N802 (http.server's name)
                body = self.rfile.read(int(self.headers.get("Content-Length", 0)))
                fake.auth_headers.append(self.headers.get("Authorization"))
                if fake.token and self.headers.get("Authorization") != f"Bearer {fake.token}":
                    return self._send(401, {"detail": "bad token"})
                if self.path not in fake.paths:
                    return self._send(404, {"detail": "not found"})
                request = RankRequest.model_validate_json(body)
                fake.requests.append(request)
                if fake.mode == "error":
                    return self._send(503, {"detail": "no worker"})
                if fake.mode == "slow":
                    time.sleep(fake.delay_s)
                if fake.mode == "garbage":
                    return self._send(200, {"ranking": "not a list"})
                answer = fake.answer(request)
                self._send(200, json.loads(answer.model_dump_json(exclude={"knowledge"} if self.path == "/v1/rank"
                                                                  else None)))

            def _send(self, status: int, payload: dict) -> None:
                data = json.dumps(payload).encode()
                self.send_response(status)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(data)))
                self.end_headers()
                self.wfile.write(data)

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.server.daemon_threads = True
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}"
        self._thread = threading.Thread(target=self.server.serve_forever, daemon=True)

    def answer(self, request: RankRequest) -> RankResponse:
        ids = [c.id for c in request.candidates]
        if self.forced is not None and sorted(self.forced) == sorted(ids):
            ranking = list(self.forced)
        else:
            ranking = [c.id for c in sorted(request.candidates, key=lambda c: (-len(c.objects), c.id))]
        order = [ids.index(i) for i in ranking]
        knowledge = self.knowledge or dict(zip(ids, rank_distribution(len(ids), order, request.rrf_k)))
        return RankResponse(
            ranking=ranking, scores={i: reciprocal_rank(r, request.rrf_k) for r, i in enumerate(ranking, 1)},
            rooms={i: "bathroom" for i in ids}, knowledge=knowledge, backend="fake", parse={"status": "ok"}, llm_calls=1,
            request_id=request.request_id,
        )

    def __enter__(self) -> FakeRanker:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.server.shutdown()
        self.server.server_close()
