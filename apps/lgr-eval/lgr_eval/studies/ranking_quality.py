"""`lgr eval-ranker`: how much a ranking knows, measured offline against the oracle (issue 13).

    lgr eval-ranker record --set tuning --episodes 6 --seed 1 --out results/rq/tuning.jsonl
    lgr eval-ranker score results/rq/tuning.jsonl --variants shipped,shuffled,embedding:range=3,embedding:w=0.3

`record` drives episodes in process (the policy of `--policy`, on the real ranker by default)
and writes, for every viewpoint's ranking request, one JSON line: the query the mapper built
(target, each view's candidate objects), what the robot's own sensing says about each view
(every detection with its label, score, range and bearing; the depth's free range; the
frontiers in the view's sector and the objects the map remembers near them), the answer of the
ranker that drove, and the oracle's order for the same viewpoint (`bounds.oracle_order`) with
each view's oracle distance. Two ground-truth facts are logged for diagnosis only (never an
input of a variant that claims to be a ranker): the room each view looks into and the rooms
that hold the target.

`score` re-ranks every logged request with each variant and compares it with the oracle:

- `top1`: the variant's first view is the oracle's first;
- `rank`: the oracle rank (1 = best) of the variant's first view (chance: (n + 1) / 2);
- `rho`: Spearman correlation of the two orders (chance 0);
- `ndcg`: NDCG of the variant's order with gain n - oracle rank.

Means are over requests; the interval of each variant's difference in `rho` from the first
variant is a paired bootstrap over episodes (requests of one episode are not independent).

Variants: `shipped` (the order the logged ranker answered), `shuffled` (chance: a seeded random
order, averaged over 20 draws), `frontier` (no knowledge: most frontier cells first), `oracle-room` (diagnosis: the embedding ranker told each
view's true room), and `embedding[:KEY=VALUE,...]`, the embedding backend's two steps with
the knobs of `Knobs` (no knob: the shipped backend, which must give `shipped`'s order when the
log was made with it). The variants only see what the mapper could put into a query: the
robot's detections, its depth and its map.

Two controls keep a measure honest about *knowledge*. `embedding:...,target=other` scores the
same variant for another target of the logs: what a variant gains over its own control is what
it knows about the request's target; what the control keeps is knowledge-free. `--requests
unseen` keeps the requests in which the target is in no view and not on the map: with a target
in sight the navigator drives to it whatever the ranking says, so only these rankings steer the
robot (issue 13: the embedding ranker's whole lead over its control lies in the other ones).

Evaluation only: this module reads ground truth
when recording, so no service may import it.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import sys
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lgr_eval.bounds import rankers as bounds

log = logging.getLogger(__name__)


PROGRESS_M = 2.5
"""How far into a view (at most) its `progress` distance is measured from."""


def _finite(value: float) -> float | None:
    return round(value, 3) if math.isfinite(value) else None


# -- record ---------------------------------------------------------------------------------------
def _view_facts(view, detections, config, core, sector_deg: float, near_m: float, near_k: int) -> dict:
    """What the robot's own sensing says about one view (no ground truth)."""
    from lgr_mapper.occupancy import scan_view

    scan = scan_view(view, config)
    origin = (float(scan.origin[0]), float(scan.origin[2]))
    free = scan.free_range
    dets = []
    if detections is not None:
        for view_dets in detections.views:
            if view_dets.index != view.index:
                continue
            for d in view_dets.detections:
                entry = {"label": d.label, "score": round(d.score, 4),
                         "range": None if d.range_m is None else round(d.range_m, 3)}
                if d.position is not None:
                    entry["xz"] = [round(d.position[0], 3), round(d.position[2], 3)]
                    entry["bearing"] = round(bounds.bearing_deg(origin, (d.position[0], d.position[2])), 2)
                dets.append(entry)
    frontiers = []
    frame = core.occupancy.frame
    if frame is not None:
        for f in core.frontiers:
            x, z = frame.to_world(*f.representative)
            bearing = bounds.bearing_deg(origin, (x, z))
            if bounds.angle_gap(bearing, view.heading_deg) <= sector_deg / 2:
                frontiers.append({"id": f.id, "xz": [round(x, 3), round(z, 3)], "size": len(f.cells),
                                  "distance": round(math.dist(origin, (x, z)), 3), "bearing": round(bearing, 2),
                                  "objects": core.objects.labels_near(x, z, near_k, near_m)})
    return {"index": view.index, "heading": view.heading_deg, "detections": dets,
            "free_mean": round(float(np.mean(free)) if len(free) else 0.0, 3),
            "free_open": round(float(np.mean(free >= scan.max_range - 0.05)) if len(free) else 0.0, 3),
            "max_range": scan.max_range, "frontiers": frontiers}


def make_recording_robot(out, near_m: float = 4.0, near_k: int = 8, robot_id: str = "rq0"):
    """A robot of an `InProcessStack` whose every view request (module docstring) is logged to
    `out` (a text file) as the ranker app answers it."""
    from lgr_simulator import planar

    from lgr_eval.backends.inprocess import InProcessStack

    class RequestLog:
        def __init__(self) -> None:
            self.stack = InProcessStack(on_rank=self.seen)

        def seen(self, request, response) -> None:
            if request.candidates and request.candidates[0].id.startswith(bounds.VIEW_PREFIX):
                try:
                    out.write(json.dumps(self.record(request, response)) + "\n")
                    out.flush()
                except Exception:  # a log line must never stop the episode
                    log.exception("could not log a ranking request")

        def record(self, request, response) -> dict:
            stack = self.stack
            task, views = stack.task, stack.views
            xz = (views.pose.x, views.pose.z)
            order = stack.ranker.oracle_order(request, task, xz)
            truth = stack.simulator.ground_truth
            rooms = [(r.room_type, r.polygon) for r in stack.simulator.house.rooms]
            sector = stack.mapper_config.sector_deg
            by_index = {v.index: v for v in views.views}
            field, frame = truth.distance_field(task.spec.target_type), truth.frame

            def to_target(x: float, z: float) -> float:
                row, col = (int(v) for v in frame.to_cell(x, z))
                best = math.inf  # the nearest navigable cell around the point
                for r in range(row - 2, row + 3):
                    for c in range(col - 2, col + 3):
                        if frame.contains(r, c):
                            best = min(best, float(field[r, c]) + math.dist((x, z), frame.to_world(r, c)))
                return best

            records = []
            for candidate in request.candidates:
                view = by_index[int(candidate.id[len(bounds.VIEW_PREFIX):])]
                facts = _view_facts(view, stack.detections, stack.mapper_config, stack.core, sector, near_m, near_k)
                from lgr_mapper.occupancy import scan_view

                scan = scan_view(view, stack.mapper_config)
                facts["true_room"] = bounds.view_room(scan.obstacles, (float(scan.origin[0]), float(scan.origin[2])),
                                                      rooms, planar.points_in_polygon)
                facts["objects"] = list(candidate.objects)
                facts["frontier_cells"] = candidate.frontier_cells
                # Diagnosis: geodesic metres to the target from a few metres into the view (as
                # far as its depth is free) and from its sector's best frontier.
                reach = max(0.0, min(PROGRESS_M, float(np.median(scan.free_range)) - 0.3))
                dx, dz = math.sin(math.radians(view.heading_deg)), math.cos(math.radians(view.heading_deg))
                facts["progress"] = _finite(to_target(xz[0] + reach * dx, xz[1] + reach * dz))
                facts["frontier_truth"] = _finite(min((to_target(*f["xz"]) for f in facts["frontiers"]),
                                                      default=math.inf))
                records.append(facts)
            house_rooms = stack.simulator.house.rooms
            target_rooms = sorted({bounds.ROOM_CATEGORY.get(r.room_type, r.room_type) for r in house_rooms
                                   for i in truth.instances_of(task.spec.target_type)
                                   if planar.points_in_polygon(np.array([i.position[0]]), np.array([i.position[2]]),
                                                               r.polygon)[0]})
            here = [r for r in rooms if planar.points_in_polygon(np.array([xz[0]]), np.array([xz[1]]), r[1])[0]]
            return {
                "house": task.spec.house_id, "episode": task.spec.episode_id, "policy": task.policy,
                "viewpoint": views.viewpoint, "xz": [round(xz[0], 3), round(xz[1], 3)], "target": request.target,
                "room_categories": list(request.room_categories), "views": records,
                "objects": [{"label": o.label, "xz": [round(o.position[0], 3), round(o.position[2], 3)],
                             "count": o.count} for o in stack.core.objects.instances()],
                "ranking": list(response.ranking), "ranked_by": response.backend,
                "oracle": [request.candidates[i].id for i in order],
                "oracle_distance": self._oracle_distances(request, task, xz),
                "truth": {"target_rooms": target_rooms,
                          "robot_room": bounds.ROOM_CATEGORY.get(here[0][0], here[0][0]) if here else None},
            }

        def _oracle_distances(self, request, task, xz) -> dict[str, float | None]:
            targets, _ = self.stack.ranker.oracle_truth(task)
            distances = bounds.view_distances(request, xz, targets, self.stack.mapper_config.sector_deg)
            return {k: None if v is None else round(v, 3) for k, v in distances.items()}

    return RequestLog().stack.robot(robot_id)


async def record(houses: list[Path], episodes: int, seed: int, policy: str, out_path: Path,
                 max_viewpoints: int = 40) -> int:
    """Drive `episodes` episodes per house with `policy` and log every view request; returns how
    many requests were logged."""
    from lgr_eval.backends.inprocess import sample_inprocess
    from lgr_eval.episodes.plan import house_ref
    from lgr_eval.episodes.runner import run_guarded
    from lgr_eval.episodes.tasks import EpisodeTask

    refs = [house_ref(p, inline=False) for p in houses]
    sampled = await sample_inprocess(refs, episodes, seed)
    tasks = [EpisodeTask(spec, ref, policy, seed, max_viewpoints) for index in range(episodes)
             for ref, specs in sampled.values() if index < len(specs) for spec in [specs[index]]]
    out_path.parent.mkdir(parents=True, exist_ok=True)
    with out_path.open("w") as out:
        robot = make_recording_robot(out)
        try:
            for number, task in enumerate(tasks, 1):
                result = await run_guarded(robot, task)
                print(f"[{number}/{len(tasks)}] {task.spec.house_id} {task.spec.episode_id}: spl {result.spl:.3f} "
                      f"{result.stop_reason}", file=sys.stderr, flush=True)
        finally:
            await robot.aclose()
    return sum(1 for _ in out_path.open())


# -- score ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Knobs:
    """What an `embedding` variant changes in the backend's two steps (defaults: the shipped
    backend's defaults; `w=0.7,soft=0,fsize=0` is the backend before issue 13's change). Every
    input is the robot's own sensing, the model's embeddings, or a setting."""

    w: float = 0.5
    """room_weight: the room term's weight against the object term."""
    T: float = 0.1
    """room temperature of an empty view's soft maximum over rooms."""
    range: float = math.inf
    """Only detections nearer than this (m) describe a view."""
    min_score: float = 0.0
    classify: str = "mean"
    """How a view's objects vote for a room: `mean` (shipped) or `max` of the cosines."""
    soft: float = 0.05
    """0: the room term is the target's affinity to the view's best room (shipped); > 0: the
    expectation over rooms with P(room | view) = softmax(room scores / soft)."""
    empty: str = "prior"
    """A view with no object: `prior` (shipped soft maximum), `last`, `first`."""
    frontier: float = 0.0
    """> 0: the objects remembered near the frontiers in the view's sector are added to its
    objects (those within this many metres of a frontier's representative)."""
    frontier_only: int = 0
    """1: a view is described by the frontier objects alone."""
    open: float = 0.0
    """Added: `open` x the share of the view's depth columns that see beyond the map range."""
    wall: float = 0.0
    """> 0: a view whose depth is free for less than this many metres on average is blocked (the
    paper's `wall`, from the robot's depth rather than from the model): it ranks after every
    open view."""
    nofront: float = 0.0
    """Subtracted from a view with no frontier in its sector."""
    fsize: float = 0.5
    """Added: `fsize` x min(1, frontier cells in the view's sector / 200)."""
    novelty: float = 0.0
    """> 0: objects within this many metres of the robot are left out (they show the room it stands in)."""
    seen: float = 1.0
    """Scales the object term ((1 - w) x max cos(target, object))."""
    target: str = "own"
    """`other`: the control: each request's target is replaced by the next other target of the
    scored logs (alphabetically), so what a variant gains over it is what it knows about *this*
    target; what it keeps is knowledge-free (e.g. "views with objects first")."""

    @classmethod
    def parse(cls, text: str) -> Knobs:
        values: dict[str, object] = {}
        fields = {f.name: f for f in dataclasses.fields(cls)}
        for item in filter(None, (p.strip() for p in text.split(","))):
            key, eq, value = item.partition("=")
            if not eq or key not in fields:
                raise ValueError(f"bad knob {item!r}; knobs: {sorted(fields)}")
            kind = type(getattr(cls(), key))
            values[key] = value if kind is str else kind(float(value))
        return cls(**values)


class EmbeddingScorer:
    """The embedding backend's vectors, and its two steps with `Knobs`."""

    def __init__(self, backend=None) -> None:
        if backend is None:
            from lgr_ranker.backends.embedding import EmbeddingBackend
            from lgr_ranker.settings import RankerConfig, RankerSettings

            backend = EmbeddingBackend.from_config(RankerConfig.from_settings(RankerSettings()))
        self.backend = backend
        self.targets: list[str] = []
        """The distinct targets of the scored logs (`score` sets them; `Knobs.target=other`)."""

    def target_of(self, record: dict, knobs: Knobs) -> str:
        from lgr_ranker.query import normalise_label

        own = normalise_label(record["target"])
        if knobs.target == "own":
            return own
        if knobs.target != "other":
            raise ValueError(f"knob target must be own or other, not {knobs.target!r}")
        others = sorted(set(self.targets) - {own})
        if not others:
            raise ValueError("target=other needs logs with at least two targets")
        return next((t for t in others if t > own), others[0])

    def objects(self, record: dict, view: dict, knobs: Knobs) -> tuple[str, ...]:
        from lgr_ranker.query import normalise_label

        labels = set()
        robot = record["xz"]
        for d in view["detections"]:
            if d["score"] < knobs.min_score or (d["range"] is not None and d["range"] > knobs.range):
                continue
            if knobs.novelty > 0 and "xz" in d and math.dist(d["xz"], robot) < knobs.novelty:
                continue
            labels.add(d["label"])
        if knobs.frontier_only:
            labels = set()
        if knobs.frontier > 0 or knobs.frontier_only:
            reach = knobs.frontier or 4.0
            for f in view["frontiers"]:
                for o in record["objects"]:
                    if math.dist(o["xz"], f["xz"]) <= reach:
                        labels.add(o["label"])
        return tuple(sorted({normalise_label(x) for x in labels} - {""}))

    def scores(self, record: dict, knobs: Knobs, given_rooms: list[str | None] | None = None) -> list[float]:
        """One score per view (higher first); blocked views pushed below all others."""
        b = self.backend
        from lgr_ranker.query import normalise_label

        categories = tuple(record["room_categories"])
        rooms = b.room_matrix(categories)
        target = b.vector(b.texts.target.format(target=self.target_of(record, knobs)))
        target_room = rooms @ target
        allowed = [i for i, n in enumerate(categories) if n.lower() not in b.texts.no_room]
        out = []
        for k, view in enumerate(record["views"]):
            objects = self.objects(record, view, knobs)
            matrix = b.object_matrix(objects)
            cos = matrix @ rooms.T
            room_scores = cos.mean(axis=0) if knobs.classify == "mean" else cos.max(axis=0)
            if given_rooms is not None and given_rooms[k] is not None:
                room_scores = np.array([1.0 if n == given_rooms[k] else 0.0 for n in categories])
            room = int(np.argmax(room_scores))
            seen = float(np.max(matrix @ target))
            if objects or (given_rooms is not None and given_rooms[k] is not None):
                if knobs.soft > 0:
                    z = room_scores[allowed] / knobs.soft
                    p = np.exp(z - z.max())
                    affinity = float(p @ target_room[allowed] / p.sum())
                else:
                    affinity = float(target_room[room])
            else:
                values = target_room[allowed] if allowed else target_room
                top = float(values.max())
                affinity = top + knobs.T * float(np.log(np.mean(np.exp((values - top) / knobs.T))))
            score = knobs.w * affinity + (1 - knobs.w) * knobs.seen * seen
            score += knobs.open * view["free_open"]
            if not view["frontiers"]:
                score -= knobs.nofront
            cells = view.get("frontier_cells")  # what the mapper sent (logs from before it did: the sector's)
            cells = sum(f["size"] for f in view["frontiers"]) if cells is None else cells
            score += knobs.fsize * min(1.0, cells / 200.0)
            if not objects and knobs.empty != "prior":
                score = 10.0 if knobs.empty == "first" else -10.0
            blocked = bool(objects) and categories[room].lower() in b.texts.no_room and knobs.soft <= 0
            blocked = blocked or (knobs.wall > 0 and view["free_mean"] < knobs.wall)
            out.append(round(score, 6) - (100.0 if blocked else 0.0))
        return out


def order_of(scores: list[float]) -> list[int]:
    return sorted(range(len(scores)), key=lambda i: (-scores[i], i))


def metrics(order: list[int], oracle_rank: list[int]) -> dict[str, float]:
    """`order`: candidate indexes best first; `oracle_rank[i]`: the oracle's 1-based rank of i."""
    n = len(order)
    top = oracle_rank[order[0]]
    rank = [0] * n
    for r, i in enumerate(order, 1):
        rank[i] = r
    d2 = sum((rank[i] - oracle_rank[i]) ** 2 for i in range(n))
    rho = 1 - 6 * d2 / (n * (n * n - 1)) if n > 1 else 0.0
    gain = [n - oracle_rank[i] for i in order]
    ideal = sorted((n - r for r in oracle_rank), reverse=True)
    dcg = sum(g / math.log2(p + 2) for p, g in enumerate(gain))
    idcg = sum(g / math.log2(p + 2) for p, g in enumerate(ideal)) or 1.0
    return {"top1": float(top == 1), "rank": float(top), "rho": rho, "ndcg": dcg / idcg}


TRUTHS = ("oracle", "progress", "frontier")
"""What a variant is compared with: the oracle's order (`bounds.oracle_order`, what the
`@oracle` runs drive on), the views ordered by the geodesic distance to the target from a few
metres into each (`progress`), or by that of the best frontier in each view's sector
(`frontier`; views without one last). Ties keep the oracle's order."""


def oracle_ranks(record: dict, truth: str = "oracle") -> list[int]:
    """The 1-based rank of each view (in record order) under `truth`."""
    ids = [f"{bounds.VIEW_PREFIX}{v['index']}" for v in record["views"]]
    position = {cid: r for r, cid in enumerate(record["oracle"], 1)}
    if truth == "oracle":
        return [position[c] for c in ids]
    key = "progress" if truth == "progress" else "frontier_truth"
    values = [v.get(key) for v in record["views"]]
    order = sorted(range(len(ids)), key=lambda i: (values[i] is None, values[i] or 0.0, position[ids[i]]))
    ranks = [0] * len(ids)
    for r, i in enumerate(order, 1):
        ranks[i] = r
    return ranks


def informative(record: dict) -> bool:
    """The oracle sees a reachable target instance in some view's sector."""
    return any(v is not None for v in record["oracle_distance"].values())


def target_known(record: dict) -> bool:
    """The target is among some view's objects or the map's remembered objects. The navigator
    then drives to it (to confirm it) whatever the ranking says, so only the other requests
    (`unseen`) are ones whose ranking steers the robot."""
    from lgr_ranker.query import normalise_label

    target = normalise_label(record["target"])
    return (any(target in {normalise_label(o) for o in v["objects"]} for v in record["views"])
            or any(normalise_label(o["label"]) == target for o in record["objects"]))


REQUESTS = {"all": lambda r: True, "unseen": lambda r: not target_known(r), "seen": target_known}
"""Which logged requests `score` keeps (`--requests`)."""


Variant = Callable[[dict], list[list[int]]]
"""A logged request -> one or more orders (several: averaged, e.g. random draws)."""


def build_variant(spec: str, scorer: Callable[[], EmbeddingScorer]) -> Variant:
    name, _, rest = spec.partition(":")
    if name == "shipped":
        def shipped(record):
            ids = [f"{bounds.VIEW_PREFIX}{v['index']}" for v in record["views"]]
            return [[ids.index(c) for c in record["ranking"]]]
        return shipped
    if name == "shuffled":
        def shuffled(record):
            n = len(record["views"])
            rng = np.random.default_rng([zlib.crc32(record["episode"].encode()), record["viewpoint"]])
            return [[int(i) for i in rng.permutation(n)] for _ in range(20)]
        return shuffled
    if name == "frontier":  # the knowledge-free ablation (bounds.frontier_order)
        def frontier(record):
            cells = [v.get("frontier_cells") if v.get("frontier_cells") is not None
                     else sum(f["size"] for f in v["frontiers"]) for v in record["views"]]
            return [sorted(range(len(cells)), key=lambda i: (-cells[i], i))]
        return frontier
    if name in ("embedding", "oracle-room"):
        knobs = Knobs.parse(rest)

        def embedding(record):
            given = [v.get("true_room") for v in record["views"]] if name == "oracle-room" else None
            return [order_of(scorer().scores(record, knobs, given))]
        return embedding
    raise ValueError(f"unknown variant {spec!r}: shipped, shuffled, frontier, embedding[:k=v,...], oracle-room[:k=v,...]")


def load(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def score(records: list[dict], specs: list[str], only_informative: bool = False, boot: int = 1000,
          seed: int = 0, truth: str = "oracle", scorer_factory: Callable[[], EmbeddingScorer] | None = None,
          requests: str = "all") -> list[dict]:
    """One row per variant: mean metrics over requests, and the paired bootstrap interval (over
    episodes) of its mean `rho` minus the first variant's. `requests`: a key of `REQUESTS`."""
    from lgr_ranker.query import normalise_label

    cache: list[EmbeddingScorer] = []
    targets = sorted({normalise_label(r["target"]) for r in records})

    def scorer() -> EmbeddingScorer:
        if not cache:
            cache.append(scorer_factory() if scorer_factory is not None else EmbeddingScorer())
            cache[0].targets = targets
        return cache[0]

    chosen = [r for r in records if (informative(r) or not only_informative) and REQUESTS[requests](r)]
    per_variant = []
    for spec in specs:
        variant = build_variant(spec, scorer)
        rows = []
        for record in chosen:
            ranks = oracle_ranks(record, truth)
            draws = [metrics(order, ranks) for order in variant(record)]
            rows.append({k: float(np.mean([d[k] for d in draws])) for k in draws[0]})
        per_variant.append(rows)
    episodes = sorted({r["episode"] for r in chosen})
    index = {e: i for i, e in enumerate(episodes)}
    groups = np.array([index[r["episode"]] for r in chosen])
    rng = np.random.default_rng(seed)
    samples = [rng.integers(0, len(episodes), len(episodes)) for _ in range(boot)] if episodes else []
    base = np.array([row["rho"] for row in per_variant[0]]) if per_variant else np.array([])
    out = []
    for spec, rows in zip(specs, per_variant):
        row = {"variant": spec, "requests": len(rows)}
        for key in ("top1", "rank", "rho", "ndcg"):
            row[key] = float(np.mean([r[key] for r in rows])) if rows else math.nan
        diff = np.array([r["rho"] for r in rows]) - base
        per_episode = np.array([diff[groups == i].mean() for i in range(len(episodes))]) if episodes else diff
        means = [per_episode[s].mean() for s in samples] if samples else [0.0]
        row["d_rho"] = float(per_episode.mean()) if len(per_episode) else math.nan
        row["d_rho_lo"], row["d_rho_hi"] = (float(np.percentile(means, 2.5)), float(np.percentile(means, 97.5)))
        out.append(row)
    return out


def table(rows: list[dict]) -> str:
    lines = ["| variant | requests | top1 | top rank | rho | ndcg | d rho vs first [95 %] |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['variant']} | {r['requests']} | {r['top1']:.3f} | {r['rank']:.2f} | {r['rho']:+.3f} | "
                     f"{r['ndcg']:.3f} | {r['d_rho']:+.3f} [{r['d_rho_lo']:+.3f}, {r['d_rho_hi']:+.3f}] |")
    return "\n".join(lines)
