"""Ranker benchmarks (DESIGN §8), run from the repo root: `python benchmarks/bench_ranker.py`.

- `ranker_inprocess_ms`: warm per-request time of the embedding backend in one process, on
  evaluation-like requests (8 views drawn from a fixed vocabulary), as `lgr eval --mode
  inprocess` calls it.
- `ranker_workers_2_rps` vs `ranker_workers_1_rps`: requests/s through `lgr ranker api` and
  a real redis-server with 1 and 2 `lgr ranker worker` processes, each pinned to one torch
  thread, on requests with new wording (each worker must encode ~32 texts per job, so the work
  is the model's, not HTTP's); p50/p99 latency ride along. Target: ratio >= 1.5.
- `ranker_cache_hit_ms` vs a bare uvicorn echo endpoint: median latency of a cached answer over
  HTTP (inline API, in-memory cache). Target: ratio < 2.
- `ranker_room_accuracy` and `ranker_target_hit_rate`: top-1 room accuracy on the hand-written
  classification set (tests/ranker/data), beside the one-sentence-per-view text design; and how
  often the top-ranked of 8 views (one per room) shows a room where the target belongs, beside
  the expected rate of a random ranking.
- `houses`: `ranker_house_room_accuracy` and `ranker_house_hit_rate` of the backend that the
  `LGR_RANKER_*` settings name, on the house-view cases (tests/ranker/data/house_views.json)
  that `cases` writes from the simulator's ground truth (see `houses` and `make_cases`).
- `prompts`: calls, tokens sent and parse status per viewpoint of the `paper` and `compact`
  styles against the tests' canned OpenAI-compatible server (see `prompt_costs`).
- `llm`: the `llm` backend's time per ranking on the house-view cases, Gemma on torch beside
  llama-cpp-python where that is installed, and how often the two give the same answers.
"""

from __future__ import annotations

import asyncio
import json
import os
import random
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import httpx  # noqa: E402
import numpy as np  # noqa: E402

from benchmarks.common import emit, log, median_ms  # noqa: E402
from tests.conftest import free_port  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
DATA = REPO / "tests" / "ranker" / "data"
HOUSE_VIEWS = DATA / "house_views.json"
HOUSES = REPO / "data" / "houses"
ROOM_OF_TYPE = {"Bathroom": "bathroom", "Bedroom": "bedroom", "Kitchen": "kitchen", "LivingRoom": "living room"}
"""ProcTHOR room types -> the paper's room categories (the only four the bundled houses have)."""
MIN_PIXEL_AREA = 50
"""A visible instance smaller than this is left out (the perception service's `min_pixel_area`)."""
PYTHON = sys.executable
VOCABULARY = ("bed", "pillow", "lamp", "sofa", "television", "toilet", "sink", "mirror", "stove", "refrigerator",
              "microwave", "desk", "laptop", "chair", "table", "bookshelf", "washing machine", "towel", "plant",
              "painting", "window", "door", "rug", "armchair", "dining table", "cabinet", "vase", "book")
TARGETS = ("toilet", "bed", "sofa", "television", "refrigerator", "laptop", "plant", "sink")
ECHO = '''
async def app(scope, receive, send):
    if scope["type"] != "http":
        return
    body, more = b"", True
    while more:
        message = await receive()
        body += message.get("body", b"")
        more = message.get("more_body", False)
    await send({"type": "http.response.start", "status": 200, "headers": [(b"content-type", b"application/json")]})
    await send({"type": "http.response.body", "body": body})
'''


def eval_like(rng: random.Random, i: int) -> dict:
    return {"target": TARGETS[i % len(TARGETS)], "candidates": [
        {"id": f"v{k}", "heading_deg": 45.0 * k, "objects": rng.sample(VOCABULARY, rng.randint(0, 4))}
        for k in range(8)]}


def novel(run: str, i: int) -> dict:
    """A request whose object texts no worker has encoded yet."""
    return {"target": TARGETS[i % len(TARGETS)], "request_id": f"{run}-{i}", "candidates": [
        {"id": f"v{k}", "objects": [f"{VOCABULARY[(i + k + j) % len(VOCABULARY)]} {run} {i} {k} {j}" for j in range(4)]}
        for k in range(8)]}


def isolated_env(**extra: str) -> dict[str, str]:
    """Processes of this benchmark talk to no Zenoh peer outside it (an `lgr up` may be running)."""
    env = {**os.environ, "LGR_ROBOT_ID": "bench", "LGR_ZENOH_LISTEN": "tcp/127.0.0.1:0",
           "LGR_ZENOH_CONNECT": f"tcp/127.0.0.1:{free_port()}", "LGR_LOG_LEVEL": "WARNING",
           "HF_HUB_OFFLINE": "1", "TRANSFORMERS_OFFLINE": "1", "LGR_RANKER_TORCH_THREADS": "1"}
    env.pop("LGR_REDIS_URL", None)
    env.update(extra)
    return env


def spawn(args: list[str], env: dict[str, str]) -> subprocess.Popen:
    return subprocess.Popen(args, env=env, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def stop(process: subprocess.Popen) -> None:
    if process.poll() is None:
        process.send_signal(signal.SIGTERM)
        try:
            process.wait(timeout=20)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def wait_http(url: str, timeout_s: float = 120.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            if httpx.get(url, timeout=1.0).status_code == 200:
                return
        except httpx.TransportError:
            pass
        time.sleep(0.1)
    raise RuntimeError(f"{url} did not become ready")


def inprocess() -> None:
    from lgr_common.messages import RankRequest

    from lgr_ranker import Ranker, RankerConfig

    async def run() -> float:
        ranker = Ranker.from_config(RankerConfig(cache_items=1))  # a 1-item cache: every request is computed
        await ranker.warm_up()
        rng = random.Random(0)
        requests = [RankRequest.model_validate(eval_like(rng, i)) for i in range(400)]
        for request in requests:  # warm-up: every object text encoded once
            await ranker.rank(request)
        rng = random.Random(1)
        fresh = [RankRequest.model_validate(eval_like(rng, i)) for i in range(400)]
        started = time.perf_counter()
        for request in fresh:
            await ranker.rank(request)
        elapsed = (time.perf_counter() - started) * 1000.0 / len(fresh)
        await ranker.close()
        return elapsed

    emit("ranker_inprocess_ms", asyncio.run(run()), "ms/request", requests=400, views=8)


async def burst(url: str, run: str, n: int, concurrency: int) -> tuple[float, list[float]]:
    latencies: list[float] = []
    gate = asyncio.Semaphore(concurrency)
    async with httpx.AsyncClient(base_url=url, timeout=120) as client:
        async def one(i: int) -> None:
            async with gate:
                started = time.perf_counter()
                reply = await client.post("/v1/rank", json=novel(run, i))
                reply.raise_for_status()
                latencies.append((time.perf_counter() - started) * 1000.0)

        started = time.perf_counter()
        await asyncio.gather(*(one(i) for i in range(n)))
        return n / (time.perf_counter() - started), latencies


def workers(redis_url: str, rounds: int = 3) -> None:
    """Rounds alternate 1 and 2 workers and report medians, which keeps the background load of
    a shared machine from favouring either side. The second worker is stopped (SIGTERM: it
    leaves the group) for the one-worker runs and started again for the two-worker runs; a
    merely paused worker would still be handed jobs by Redis while blocked in XREADGROUP."""
    import redis

    port = free_port()
    url = f"http://127.0.0.1:{port}"
    env = isolated_env(LGR_REDIS_URL=redis_url, LGR_RANKER_JOB_TIMEOUT_S="120")
    api = spawn([PYTHON, "-m", "lgr_cli", "ranker", "api", "--host", "127.0.0.1", "--port", str(port)], env)
    procs = [spawn([PYTHON, "-m", "lgr_cli", "ranker", "worker"], env)]
    client = redis.Redis.from_url(redis_url)
    results: dict[int, list[tuple[float, list[float]]]] = {1: [], 2: []}

    def joined(count: int) -> None:
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline:
            try:
                if len(client.xinfo_consumers("lgr:ranker:jobs", "workers")) >= count:
                    return
            except redis.ResponseError:
                pass
            time.sleep(0.2)
        raise RuntimeError(f"{count} workers did not join")

    try:
        wait_http(f"{url}/readyz")
        joined(1)
        asyncio.run(burst(url, "warm", 8, 4))  # connections and first jobs
        for round_ in range(rounds):
            results[1].append(asyncio.run(burst(url, f"r{round_}w1", 32, 8)))
            procs.append(spawn([PYTHON, "-m", "lgr_cli", "ranker", "worker"], env))
            joined(2)
            results[2].append(asyncio.run(burst(url, f"r{round_}w2", 32, 8)))
            stop(procs.pop())
            log(f"round {round_}: {results[1][-1][0]:.2f} vs {results[2][-1][0]:.2f} requests/s")
        rates = {count: statistics.median(r for r, _ in runs) for count, runs in results.items()}
        for count in (1, 2):
            latencies = [ms for _, lat in results[count] for ms in lat]
            emit(f"ranker_workers_{count}_rps", rates[count], "requests/s",
                 peer="ranker_workers_1_rps" if count == 2 else None, peer_value=rates[1] if count == 2 else None,
                 p50_ms=round(statistics.median(latencies), 1), p99_ms=round(float(np.percentile(latencies, 99)), 1),
                 requests=32 * rounds, concurrency=8, torch_threads=1)
    finally:
        for proc in procs:
            stop(proc)
        client.close()
        stop(api)


def cache_hit() -> None:
    port, echo_port = free_port(), free_port()
    with tempfile.TemporaryDirectory() as folder:
        (Path(folder) / "echo_app.py").write_text(ECHO)
        echo = spawn([PYTHON, "-m", "uvicorn", "echo_app:app", "--host", "127.0.0.1", "--port", str(echo_port),
                      "--log-level", "warning", "--no-access-log", "--app-dir", folder], isolated_env())
        api = spawn([PYTHON, "-m", "lgr_cli", "ranker", "api", "--host", "127.0.0.1", "--port", str(port)],
                    isolated_env())
        try:
            wait_http(f"http://127.0.0.1:{port}/readyz")
            wait_http(f"http://127.0.0.1:{echo_port}/")
            body = eval_like(random.Random(5), 0)
            with httpx.Client(timeout=30) as client:
                client.post(f"http://127.0.0.1:{port}/v1/rank", json=body).raise_for_status()  # now cached
                assert client.post(f"http://127.0.0.1:{port}/v1/rank", json=body).json()["cached"]
                hit = median_ms(lambda: client.post(f"http://127.0.0.1:{port}/v1/rank", json=body), repeat=300, warmup=20)
                peer = median_ms(lambda: client.post(f"http://127.0.0.1:{echo_port}/", json=body), repeat=300, warmup=20)
            emit("ranker_cache_hit_ms", hit, "ms", peer="uvicorn_echo_ms", peer_value=peer)
        finally:
            stop(api)
            stop(echo)


def accuracy() -> None:
    from lgr_common.messages import RankRequest

    from lgr_ranker.backends.embedding import EmbeddingBackend
    from lgr_ranker.query import normalise
    from lgr_ranker.settings import RankerConfig, RankerSettings

    backend = EmbeddingBackend.from_config(RankerConfig.from_settings(RankerSettings(ranker_backend="embedding")))
    data = json.loads((DATA / "room_classification.json").read_text())
    rooms = tuple(data["room_categories"])
    matrix = backend.room_matrix(rooms)

    def objects_of(case: dict) -> tuple[str, ...]:
        request = RankRequest.model_validate({"target": "x", "candidates": [{"id": "c", "objects": case["objects"]}]})
        return normalise(request, "paper").candidates[0].objects

    def sentence(objects: tuple[str, ...]) -> np.ndarray:
        if not objects:
            return backend.vector(backend.texts.nothing) @ matrix.T
        listed = ", ".join(objects[:-1]) + (" and " if len(objects) > 1 else "") + objects[-1]
        return backend.vector(f"a room with {listed}") @ matrix.T

    cases = data["cases"]
    ours = sum(rooms[int(backend.room_scores(objects_of(c), matrix).argmax())] == c["room"] for c in cases) / len(cases)
    peer = sum(rooms[int(sentence(objects_of(c)).argmax())] == c["room"] for c in cases) / len(cases)
    emit("ranker_room_accuracy", ours, "top-1", peer="one_sentence_per_view", peer_value=peer, cases=len(cases))

    targets = json.loads((DATA / "target_rooms.json").read_text())["targets"]
    by_room = {room: [c for c in cases if c["room"] == room] for room in rooms}
    hits = trials = 0
    expected_random = 0.0
    for t, (target, good) in enumerate(targets.items()):
        for trial in range(10):
            views = [by_room[room][(trial * 7 + j) % len(by_room[room])] for j, room in enumerate(rooms)]
            random.Random(t * 100 + trial).shuffle(views)
            query = normalise(RankRequest.model_validate({"target": target, "room_categories": list(rooms),
                                                          "candidates": [{"id": str(k), "objects": v["objects"]}
                                                                         for k, v in enumerate(views)]}), "paper")
            best = views[backend.rank_sync(query).order[0]]
            hits += best["room"] in good
            expected_random += sum(v["room"] in good for v in views) / len(views)
            trials += 1
    emit("ranker_target_hit_rate", hits / trials, "top-1", peer="random_ranking", peer_value=expected_random / trials,
         rankings=trials)


def houses(path: Path = HOUSE_VIEWS) -> dict:
    """Room accuracy and target-direction hit rate of the configured backend (LGR_RANKER_*
    settings: `embedding` unless told otherwise) on the house-view cases (`make_cases`).

    - `ranker_house_room_accuracy`: the room of each view with a detected object, beside always
      answering the most frequent true room.
    - `ranker_house_hit_rate`: per viewpoint and per target the house has, whether the top-ranked
      of the 8 views looks into a room that holds the target, over the viewpoints where some but
      not all views do; beside the expected rate of a random ranking. `unseen` is the same over
      the viewpoints where no view shows the target itself (only room knowledge can help there).
    """
    from lgr_ranker import Ranker, RankerSettings

    result = asyncio.run(house_measures(Ranker.from_settings(RankerSettings()), path))
    emit("ranker_house_room_accuracy", result["room_accuracy"], "top-1", peer="most_frequent_room",
         peer_value=result["majority_room"], views=result["views"], backend=result["backend"])
    emit("ranker_house_hit_rate", result["hit_rate"], "top-1", peer="random_ranking", peer_value=result["random"],
         rankings=result["rankings"], unseen=round(result["unseen_hit_rate"], 4),
         unseen_random=round(result["unseen_random"], 4), unseen_rankings=result["unseen_rankings"],
         backend=result["backend"])
    return result


async def house_measures(ranker, path: Path = HOUSE_VIEWS) -> dict:
    """`houses`' measures of one ranker (warmed up and closed here)."""
    return (await house_measures_of([ranker], path))[0]


async def house_measures_of(rankers: list, path: Path = HOUSE_VIEWS) -> list[dict]:
    """`houses`' measures of each ranker (warmed up and closed here), each request asked of every
    ranker in turn (so a busy machine slows them alike), with every answer kept (`answers`: per
    ranking its rooms and its order) and the mean time per ranking."""
    from lgr_common.messages import RankRequest

    data = json.loads(path.read_text())
    rooms = data["room_categories"]
    for ranker in rankers:
        await ranker.warm_up()
    tallies = [{"correct": 0, "hits": 0, "unseen_hits": 0, "calls": 0, "seconds": 0.0, "answers": []} for _ in rankers]
    classified = trials = unseen_trials = 0
    expected = unseen_expected = 0.0
    truth: list[str] = []
    try:
        for viewpoint in data["viewpoints"]:
            views = viewpoint["views"]
            candidates = [{"id": f"v{k}", "heading_deg": v["heading_deg"], "objects": v["objects"]}
                          for k, v in enumerate(views)]
            for target, good in viewpoint["target_rooms"].items():
                right = [v["room"] in good for v in views]
                request = RankRequest.model_validate({"target": target, "room_categories": rooms,
                                                      "candidates": candidates})
                responses = []
                for ranker, tally in zip(rankers, tallies):
                    started = time.perf_counter()
                    response = await ranker.rank(request)
                    tally["seconds"] += time.perf_counter() - started
                    tally["answers"].append((response.rooms, response.ranking))
                    tally["calls"] += response.llm_calls
                    responses.append(response)
                first_target = target == next(iter(viewpoint["target_rooms"]))  # rooms once per viewpoint
                if first_target:
                    for k, v in enumerate(views):
                        if v["room_from"] == "objects" and v["objects"]:
                            classified += 1
                            truth.append(v["room"])
                            for response, tally in zip(responses, tallies):
                                tally["correct"] += response.rooms[f"v{k}"] == v["room"]
                if not any(right) or all(right):
                    continue
                unseen = not any(target in v["objects"] for v in views)
                trials += 1
                expected += sum(right) / len(right)
                unseen_trials += unseen
                unseen_expected += unseen * sum(right) / len(right)
                for response, tally in zip(responses, tallies):
                    hit = right[int(response.ranking[0][1:])]
                    tally["hits"] += hit
                    tally["unseen_hits"] += hit and unseen
    finally:
        for ranker in rankers:
            await ranker.close()
    majority = max(truth.count(r) for r in set(truth)) / len(truth)
    return [{"backend": ranker.backend.name, "room_accuracy": t["correct"] / classified, "views": classified,
             "majority_room": majority, "hit_rate": t["hits"] / trials, "rankings": trials,
             "random": expected / trials, "unseen_hit_rate": t["unseen_hits"] / max(unseen_trials, 1),
             "unseen_rankings": unseen_trials, "unseen_random": unseen_expected / max(unseen_trials, 1),
             "llm_calls": t["calls"], "answers": t["answers"],
             "ms_per_ranking": t["seconds"] * 1000.0 / len(t["answers"])} for ranker, t in zip(rankers, tallies)]


class LlamaCppModel:
    """The `llm` backend's model as it was before issue 30: the same GGUF file on
    llama-cpp-python (a C++ build), behind `GemmaModel`'s two methods, so `RoomScorer` and
    `LlmBackend` run unchanged on it. The peer of `llm`; used only when llama_cpp is installed."""

    def __init__(self, path: Path, threads: int) -> None:
        import llama_cpp

        self.llama = llama_cpp.Llama(model_path=str(path), n_ctx=1024, n_batch=512, n_threads=threads,
                                     n_threads_batch=threads, logits_all=False, seed=0, verbose=False)

    def tokenize(self, text: str, bos: bool = True) -> list[int]:
        return list(self.llama.tokenize(text.encode("utf-8"), add_bos=bos, special=False))

    def run(self, tokens: list[int], prefix=None):
        import torch

        self.llama.reset()
        self.llama.eval(tokens)  # llama.cpp's Python API keeps no prefix: the whole text again
        logits = np.ctypeslib.as_array(self.llama._ctx.get_logits(), shape=(self.llama.n_vocab(),))
        return torch.from_numpy(logits.copy()), None


def llm(path: Path = HOUSE_VIEWS, threads: int = 2) -> None:
    """The `llm` backend (Gemma 3 270M) on the house-view cases, per prompt style, from a cold
    cache (every question asked once, as an evaluation's first episodes ask them):

    - `ranker_llm_<style>_ms_per_ranking`: mean time per ranking of Gemma on torch (this
      backend), beside the same backend on llama-cpp-python (its implementation before issue 30)
      where llama_cpp is installed (`pip install llama-cpp-python`, a C++ build);
    - `ranker_llm_<style>_same_rooms` and `_same_ranking`: the fidelity of the two, the share of
      views given the same room and of rankings with the same order, and both room accuracies
      and hit rates (`houses`' measures).
    """
    from lgr_ranker import Ranker, RankerConfig
    from lgr_ranker.backends.llm import LlmBackend, LlmTexts, RoomScorer, model_path
    from lgr_ranker.prompts import load_prompts

    try:
        import llama_cpp  # noqa: F401
    except ImportError:
        llama_cpp = None
        log("bench_ranker llm: llama-cpp-python is not installed: no peer (the backend before issue 30)")
    prompts = load_prompts()["paper"]
    for style in ("compact", "paper"):
        config = RankerConfig(backend="llm", prompt_style=style, cache_items=1, torch_threads=threads)
        rankers = [Ranker.from_config(config)]
        if llama_cpp is not None:
            backend = LlmBackend(lambda: RoomScorer(LlamaCppModel(model_path(), threads)), LlmTexts.load(), prompts)
            rankers.append(Ranker(backend, prompt_style=style))
        ours, *rest = asyncio.run(house_measures_of(rankers, path))
        peer = rest[0] if rest else None
        extra = {"rankings": len(ours["answers"]), "threads": threads, "room_accuracy": round(ours["room_accuracy"], 4),
                 "hit_rate": round(ours["hit_rate"], 4), "unseen_hit_rate": round(ours["unseen_hit_rate"], 4)}
        if peer:
            extra.update(peer_room_accuracy=round(peer["room_accuracy"], 4), peer_hit_rate=round(peer["hit_rate"], 4),
                         peer_unseen_hit_rate=round(peer["unseen_hit_rate"], 4))
        emit(f"ranker_llm_{style}_ms_per_ranking", ours["ms_per_ranking"], "ms/ranking",
             peer="llama-cpp-python" if peer else None, peer_value=peer["ms_per_ranking"] if peer else None, **extra)
        if peer:
            pairs = list(zip(ours["answers"], peer["answers"]))
            views = [(a[0][k], b[0][k]) for a, b in pairs for k in a[0]]
            emit(f"ranker_llm_{style}_same_rooms", sum(x == y for x, y in views) / len(views), "share",
                 views=len(views))
            emit(f"ranker_llm_{style}_same_ranking", sum(a[1] == b[1] for a, b in pairs) / len(pairs), "share",
                 same_top1=round(sum(a[1][0] == b[1][0] for a, b in pairs) / len(pairs), 4), rankings=len(pairs))


def prompt_costs(path: Path = HOUSE_VIEWS, limit: int = 60) -> None:
    """Calls, tokens sent and parse status per viewpoint of the `openai` backend, `paper` vs
    `compact`, against the tests' canned OpenAI-compatible server (tests/ranker/ranker_support):
    the scripted model (a well-behaved answer to each prompt) and the messy corpus (each ranking
    or compact call answered by the next answer of tests/ranker/data/ranking_answers.json; the
    classifications by the scripted model). Tokens are counted with Gemma 3's tokenizer when
    llama-cpp-python and the model are installed, else estimated as characters / 4. The first
    `limit` viewpoints' first target are used.
    """
    from starlette.applications import Starlette
    from starlette.requests import Request
    from starlette.responses import JSONResponse
    from starlette.routing import Route

    from lgr_common.messages import RankRequest

    from lgr_ranker import Ranker
    from tests.ranker.ranker_support import chat_backend, scripted_answer, serving

    count_tokens, tokenizer = _token_counter()
    data = json.loads(path.read_text())
    corpus = [c["answer"] for c in json.loads((DATA / "ranking_answers.json").read_text())["cases"]]
    requests = [RankRequest.model_validate({"target": next(iter(vp["target_rooms"])), "room_categories":
                                            data["room_categories"], "candidates": [
        {"id": f"v{k}", "objects": v["objects"]} for k, v in enumerate(vp["views"])]})
        for vp in data["viewpoints"] if vp["target_rooms"]][:limit]

    def app(mode: str, log_: list[list[dict]]) -> Starlette:
        state = {"next": 0}

        async def answer(request: Request) -> JSONResponse:
            body = await request.json()
            log_.append(body["messages"])
            turns = [(m["role"], m["content"]) for m in body["messages"] if m["role"] != "system"]
            if mode == "corpus" and not turns[-1][1].startswith("The detected objects are:"):
                text = corpus[state["next"] % len(corpus)]
                state["next"] += 1
            else:
                text = scripted_answer(turns)
            return JSONResponse({"choices": [{"index": 0, "message": {"role": "assistant", "content": text}}]})

        return Starlette(routes=[Route("/v1/chat/completions", answer, methods=["POST"])])

    async def run(style: str, mode: str) -> dict:
        sent: list[list[dict]] = []
        statuses: dict[str, int] = {}
        async with serving(app(mode, sent)) as url:
            backend = chat_backend("openai", url)
            ranker = Ranker(backend, None)
            for request in requests:
                response = await ranker.rank(request.model_copy(update={"prompt_style": style}))
                statuses[response.parse.status] = statuses.get(response.parse.status, 0) + 1
            await backend.close()
        tokens = sum(count_tokens("\n".join(m["content"] for m in messages)) for messages in sent)
        chars = sum(len(m["content"]) for messages in sent for m in messages)
        return {"style": style, "answers": mode, "calls_per_viewpoint": len(sent) / len(requests),
                "tokens_per_viewpoint": tokens / len(requests), "chars_per_viewpoint": chars / len(requests),
                "parse": {k: round(v / len(requests), 4) for k, v in sorted(statuses.items())}}

    for mode in ("scripted", "corpus"):
        for style in ("paper", "compact"):
            result = asyncio.run(run(style, mode))
            emit(f"ranker_prompt_{style}_{mode}_tokens", result["tokens_per_viewpoint"], "tokens/viewpoint",
                 calls=result["calls_per_viewpoint"], chars=round(result["chars_per_viewpoint"], 1),
                 parse=result["parse"], tokenizer=tokenizer, viewpoints=len(requests))


def _token_counter():
    """Gemma 3's tokenizer (from the GGUF file of the `llm` extra) when it is installed, else chars / 4."""
    from lgr_common.errors import BackendError

    try:
        from lgr_ranker.backends.gemma import SpmTokenizer, read_gguf
        from lgr_ranker.backends.llm import model_path

        tokenizer = SpmTokenizer.from_fields(read_gguf(model_path())[0])
        return (lambda text: len(tokenizer.encode(text, bos=False))), "gemma3"
    except (ImportError, BackendError):
        return (lambda text: (len(text) + 3) // 4), "chars/4"


def make_cases(out: Path = HOUSE_VIEWS, poses_per_house: int = 12, seed: int = 0) -> None:
    """Writes the house-view cases from the simulator's ground truth, never from the scene priors.

    For each bundled house, `poses_per_house` reachable poses (`GroundTruth.sample_poses`), and at
    each the 8 views the robot captures. A view's `objects` are the labels of the instances its
    segmentation shows with at least MIN_PIXEL_AREA pixels within the depth sensor's range (the
    building's parts, `NOT_OBJECTS`, left out): what a perfect detector would report. Its `room`
    is the room holding most of those pixels (each instance's room is the one whose floor holds
    its centre); a view with no object gets the room of the point at the image centre (`null`
    when that point is outside every room). `target_rooms` lists, per target of the default
    vocabulary that the house has, the rooms holding an instance of it.
    """
    from lgr_common.messages import HouseRef
    from lgr_common.vocabulary import NOT_OBJECTS, TARGET_TYPES, label_of

    from lgr_simulator import planar
    from lgr_simulator.config import RenderConfig, SimulatorConfig
    from lgr_simulator.simulator import Simulator

    viewpoints = []
    for path in sorted(HOUSES.glob("*.json")):
        # One simulator per house, on pybullet's CPU renderer: the same pixels on every machine,
        # and no EGL context torn down between houses.
        sim = Simulator(robot_id="ranker-cases", config=SimulatorConfig(render=RenderConfig(renderer="tiny")))
        try:
            house = sim.load_house(HouseRef(house_id=path.stem, path=str(path.resolve())))
            room_name = {r.id: ROOM_OF_TYPE.get(r.room_type) for r in house.rooms}
            by_instance = {o.instance_id: o for o in house.objects}
            targets = {label_of(t): sorted({room_name[o.room_id] for o in house.objects
                                            if o.object_type == t and room_name.get(o.room_id)})
                       for t in TARGET_TYPES}
            for pose in sim.ground_truth.sample_poses(poses_per_house, seed):
                views = []
                for k in range(sim.config.render.views):
                    heading = k * 360.0 / sim.config.render.views
                    frame = sim.render(pose.x, pose.z, heading)
                    ids, counts = np.unique(frame.instances, return_counts=True)
                    pixels: dict[str, int] = {}
                    objects = set()
                    for i, n in zip(ids.tolist(), counts.tolist()):
                        obj = by_instance.get(i)
                        if obj is None or obj.object_type in NOT_OBJECTS or n < MIN_PIXEL_AREA:
                            continue
                        if not np.isfinite(frame.depth_m[frame.instances == i]).any():
                            continue  # beyond the sensor's range
                        objects.add(label_of(obj.object_type))
                        if room_name.get(obj.room_id):
                            pixels[room_name[obj.room_id]] = pixels.get(room_name[obj.room_id], 0) + n
                    if pixels:
                        room, source = max(sorted(pixels), key=pixels.__getitem__), "objects"
                    else:
                        h, w = frame.depth_m.shape
                        centre = frame.depth_m[h // 2 - 4:h // 2 + 4, w // 2 - 4:w // 2 + 4]
                        depth = float(np.nanmedian(centre)) if np.isfinite(centre).any() else 5.0
                        point = frame.camera_to_world[:3, 3] + depth * frame.camera_to_world[:3, 2]
                        room = next((room_name[r.id] for r in house.rooms
                                     if planar.point_in_polygon(float(point[0]), float(point[2]), r.polygon)), None)
                        source = "centre"
                    views.append({"heading_deg": heading, "objects": sorted(objects), "room": room,
                                  "room_from": source})
                viewpoints.append({"house": path.stem, "x": round(pose.x, 3), "z": round(pose.z, 3),
                                   "views": views, "target_rooms": {t: r for t, r in targets.items() if r}})
        finally:
            sim.close()
        log(f"{path.stem}: {poses_per_house} viewpoints")
    out.write_text(json.dumps({
        "about": "Views of the bundled houses (data/houses) with their true room, from the simulator's ground "
                 "truth: written by `python benchmarks/bench_ranker.py cases` (see make_cases).",
        "room_categories": ["bathroom", "bedroom", "reception room", "laundry room", "kitchen", "home office",
                            "living room", "wall"],
        "poses_per_house": poses_per_house, "seed": seed, "min_pixel_area": MIN_PIXEL_AREA,
        "viewpoints": viewpoints}, indent=1) + "\n")
    log(f"wrote {out}: {len(viewpoints)} viewpoints")


def main(parts: list[str]) -> None:
    """All parts, or only those named: accuracy, houses, inprocess, cache, workers; `cases`
    (alone) writes the house-view cases; `llm` (alone: minutes) times the `llm` backend."""
    if parts == ["cases"]:
        make_cases()
        return
    if parts == ["prompts"]:
        prompt_costs()
        return
    if parts == ["llm"]:
        llm()
        return
    chosen = set(parts) or {"accuracy", "houses", "inprocess", "cache", "workers"}
    if "accuracy" in chosen:
        accuracy()
    if "houses" in chosen:
        houses()
    if "inprocess" in chosen:
        inprocess()
    if "cache" in chosen:
        cache_hit()
    if "workers" not in chosen:
        return
    from lgr_common.redis_server import LocalRedis, RedisUnavailable

    try:
        server = LocalRedis()
    except RedisUnavailable as exc:
        log(f"bench_ranker: worker benchmark not run: {exc}")
        sys.exit(2)  # the other parts ran; `make bench` still says this one failed
    with server:
        workers(server.url)


if __name__ == "__main__":
    main(sys.argv[1:])
