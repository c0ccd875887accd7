"""`lgr eval --sequence N`: sequences of N queries in one site, with MRID's memory on or off.

    lgr eval --house H … --episodes E --sequence N --memory on,off [--move-prob p] [--robots 2] \\
             --policies lgr-fused --seed S --out DIR

In each house, E sequences of N queries. A sequence is planned once, the same for every memory
setting and policy, so they are compared pairwise:
- query 1 runs in the house as it is; before each later query every object moves to another
  plausible place with probability p (`lgr_simulator.rearrange`: floor objects to a free spot of
  a room of a type they stand in, objects on receptacles onto another receptacle, all from the
  house's own layout; the moves depend on (seed, house, sequence, query) only);
- each query is an ObjectNav episode of that layout, sampled as every episode is (a random
  reachable target type, a start at least 3 m from it; `GroundTruth.episodes`): the robot is
  somewhere else of the house when the next request comes, never where the last search ended,
  so memory on and off answer the same queries from the same starts;
- with `--robots R` the queries are taken in turns by R robots (query k by robot k mod R),
  sharing the sequence's site memory: what robot 0 recorded leads robot 1 (knowledge transfer).

`--memory on`: every query names the sequence's site (`{house}-s{seed}-q{sequence}`), a fresh,
empty MRID memory at the start of each sequence (`lgr_mapper.mrid.Mrid` over an in-memory store,
the same class the mapper service runs over Redis, configured from the same `LGR_MAPPER_MRID_*`
settings): the robots feed it with every viewpoint and ask it first (map-based search, then LGR),
and every query starts from the site's map the earlier ones built (`LGR_MAPPER_MRID_SITE_MAP`). `--memory off`: no site, LGR alone (today's episode).

Writes `DIR/results.json` (every episode, with `query_index`, `sequence`, `memory`, `robot`,
`found_by`, `moved`, `memory_tries`, `site_map_cells`; the summary by memory and query index; memory's paired gain over queries
2…N) and `DIR/summary.md`. In-process only, one job; `--resume` keeps the sequences
`DIR/episodes.jsonl` holds whole and runs the others (a sequence cut short from its start).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lgr_common.messages import EpisodesQuery, EpisodeSpec, HouseRef

from lgr_eval.results.report import bootstrap_ci, paired_difference
from lgr_eval.episodes.plan import Plan
from lgr_eval.episodes.runner import run_task
from lgr_eval.episodes.tasks import EpisodeRecord, EpisodeTask

log = logging.getLogger(__name__)
MEMORY_MODES = {"on": True, "off": False}
HOUR_S = 3600.0
"""MRID's logical clock advances this much between two queries of a sequence."""


@dataclass(frozen=True)
class SequenceOptions:
    """`--sequence N --memory on,off --move-prob p --robots R [--resume]`."""

    length: int
    """N: queries per sequence (the plan's `episodes` is the number of sequences per house)."""
    memory_modes: tuple[str, ...] = ("on", "off")
    move_prob: float = 0.0
    robots: int = 1
    resume: bool = False


@dataclass(frozen=True)
class Query:
    house_id: str
    sequence: int
    index: int
    """1-based."""
    layout: HouseRef
    spec: EpisodeSpec
    moved: int

    @property
    def site(self) -> str:
        return self.spec.episode_id.rsplit("-", 1)[0]


def query_seed(seed: int, house_id: str, sequence: int, index: int) -> int:
    """A non-negative seed per query (stable: crc32, never Python's hash)."""
    return zlib.crc32(f"{seed}/{house_id}/{sequence}/{index}".encode())


def plan_sequence(house: Path, sequence: int, count: int, seed: int, move_prob: float,
                  sample: Callable[[EpisodesQuery], list[EpisodeSpec]]) -> list[Query]:
    """The N queries of one sequence: layouts (objects moved with probability `move_prob`
    between queries) and one sampled episode per layout."""
    from lgr_simulator.rearrange import rearrange

    house_id = house.stem
    layout = json.loads(house.read_text())
    queries = []
    for index in range(1, count + 1):
        moved = 0
        if index > 1 and move_prob > 0:
            rng = np.random.default_rng(query_seed(seed, house_id, sequence, index))
            layout, moves = rearrange(layout, house_id, move_prob, rng)
            moved = len(moves)
        ref = HouseRef(house_id=house_id, house=layout)
        [spec] = sample(EpisodesQuery(house=ref, count=1, seed=query_seed(seed, house_id, sequence, index) & 0x7FFFFFFF))
        spec = spec.model_copy(update={"episode_id": f"{house_id}-s{seed}-q{sequence:03d}-{index}", "index": index - 1})
        queries.append(Query(house_id, sequence, index, ref, spec, moved))
    return queries


async def run_sequence(queries: list[Query], robots: list, policy: str, memory: bool, seed: int,
                       max_viewpoints: int, max_distance_m: float) -> list[EpisodeRecord]:
    """One sequence with one memory setting; `robots` (`StackRobot`s of one InProcessStack)
    take turns. With memory on, the stack's mapper starts the sequence from a fresh MRID memory
    whose clock is the query's hour plus the simulated time of the viewpoint."""
    from lgr_common.store import MemoryStore
    from lgr_mapper.mrid import Mrid
    from lgr_mapper.settings import MapperSettings

    stack = robots[0].stack
    await stack.start()
    if memory:
        stack.mapper.mrid = Mrid(MemoryStore(), MapperSettings.load().mrid_config())
    records = []
    for query in queries:
        robot = robots[(query.index - 1) % len(robots)]
        hour = (query.index - 1) * HOUR_S
        stack.mapper.clock = lambda views, hour=hour: hour + views.time_s
        robot.last_memory_tries = None
        task = EpisodeTask(query.spec, query.layout, policy, seed, max_viewpoints, max_distance_m,
                           site=query.site if memory else None, run="" if memory else "~memory-off")
        try:
            record = await run_task(robot, task)
        except Exception as exc:  # a bug in one query is recorded as its error; the run goes on
            log.exception("query %s failed", task.episode_id)
            record = EpisodeRecord.failed(task, f"{type(exc).__name__}: {exc}")
        core = robot.core if robot.core is not None and robot.core.episode_id == task.episode_id else None
        records.append(dataclasses.replace(record, query_index=query.index, sequence=query.sequence,
                                           memory=memory, robot=robot.robot_id, moved=query.moved,
                                           memory_tries=robot.last_memory_tries,
                                           site_map_cells=core.seeded_cells if core is not None else None))
    return records


def resumed_sequences(journal: Path, length: int) -> dict[tuple, list[EpisodeRecord]]:
    """`--resume`: the sequences `journal` holds whole (all `length` queries), by (house,
    sequence, policy, memory). A sequence is the unit: its later queries depend on the memory
    its earlier ones built, so one cut short is run again from its first query."""
    if not journal.is_file():
        return {}
    groups: dict[tuple, dict[int, EpisodeRecord]] = {}
    for line in journal.read_text().splitlines():
        if line.strip():
            record = EpisodeRecord(**json.loads(line))
            key = (record.house, record.sequence, record.policy, record.memory)
            groups.setdefault(key, {})[record.query_index] = record
    return {key: [by_index[i] for i in range(1, length + 1)] for key, by_index in groups.items()
            if set(by_index) == set(range(1, length + 1))}


def summarise(records: list[EpisodeRecord]) -> dict:
    """By policy and memory: SPL and success per query index (mean, 95 % bootstrap CI), found_by
    counts; memory on against off, paired over the same queries: per index and over 2…N."""
    out: dict = {"by_query": {}, "paired_on_minus_off": {}}
    policies = list(dict.fromkeys(r.policy for r in records))
    indices = sorted({r.query_index for r in records if r.query_index is not None})
    for policy in policies:
        table: dict = {}
        for memory in (True, False):
            mine = [r for r in records if r.policy == policy and r.memory is memory]
            if not mine:
                continue
            row = {}
            for index in [*indices, "2..N"]:
                cell = [r for r in mine if (r.query_index >= 2 if index == "2..N" else r.query_index == index)]
                if not cell:
                    continue
                spl = [r.spl for r in cell]
                row[str(index)] = {
                    "spl": float(np.mean(spl)), "spl_ci95": list(bootstrap_ci(spl)), "n": len(cell),
                    "success_rate": float(np.mean([r.success for r in cell])),
                    "found_by": {k: sum(1 for r in cell if r.found_by == k) for k in ("memory", "lgr")},
                    "path_length_m": float(np.mean([r.path_length_m for r in cell])),
                }
            table["on" if memory else "off"] = row
        out["by_query"][policy] = table
        by = {(r.house, r.sequence, r.query_index, r.memory): r.spl for r in records if r.policy == policy}
        paired = {}
        for index in [*indices, "2..N"]:
            pairs = [(v, by[(h, s, q, False)]) for (h, s, q, m), v in by.items()
                     if m is True and (h, s, q, False) in by and (q >= 2 if index == "2..N" else q == index)]
            if pairs:
                paired[str(index)] = paired_difference(pairs)
        out["paired_on_minus_off"][policy] = paired
    return out


def summary_markdown(summary: dict, meta: dict) -> str:
    lines = [f"# MRID sequences: {meta.get('command', '')}".rstrip(), "",
             f"Houses {', '.join(Path(h).stem for h in meta['houses'])}; {meta['sequences_per_house']} sequences of "
             f"{meta['sequence_length']} queries per house; move probability {meta['move_prob']}; robots "
             f"{meta['robots']}; seed {meta['seed']}. Cells: SPL mean [95% bootstrap CI] (n), success, found by "
             "memory/lgr.", ""]
    for policy, table in summary["by_query"].items():
        columns = list(dict.fromkeys(k for row in table.values() for k in row))
        lines += [f"## {policy}: SPL by query index", "", "| memory | " + " | ".join(f"query {c}" for c in columns) + " |",
                  "|---|" + "---|" * len(columns)]
        for memory, row in table.items():
            cells = []
            for c in columns:
                cell = row.get(c)
                if cell is None:
                    cells.append("–")
                    continue
                low, high = cell["spl_ci95"]
                found = cell["found_by"]
                cells.append(f"{cell['spl']:.3f} [{low:.2f}, {high:.2f}] ({cell['n']}), "
                             f"{cell['success_rate']:.2f}, {found['memory']}/{found['lgr']}")
            lines.append(f"| {memory} | " + " | ".join(cells) + " |")
        paired = summary["paired_on_minus_off"].get(policy, {})
        if paired:
            lines += ["", "Memory on − off, paired over the same queries [95% paired bootstrap CI] (relative):", "",
                      "| | " + " | ".join(f"query {c}" for c in paired) + " |", "|---|" + "---|" * len(paired),
                      "| on − off | " + " | ".join(
                          f"{d['diff']:+.3f} [{d['ci95'][0]:+.3f}, {d['ci95'][1]:+.3f}]"
                          + (f" ({d['relative']:+.0%})" if d.get("relative") is not None else "")
                          for d in paired.values()) + " |"]
        lines.append("")
    return "\n".join(lines)


async def run(plan: Plan, options: SequenceOptions, command: str) -> dict:
    """The whole `--sequence` run; writes DIR/results.json and DIR/summary.md, returns the results."""
    import time

    from lgr_simulator.settings import SimulatorSettings
    from lgr_simulator.simulator import Simulator

    from lgr_eval.backends.inprocess import InProcessStack

    started = time.perf_counter()
    modes = [MEMORY_MODES[m] for m in options.memory_modes]
    stack = InProcessStack()
    robots = [stack.robot(f"eval{i}") for i in range(options.robots)]
    sampler = Simulator("sampler", SimulatorSettings.load().config())
    journal = plan.out / "episodes.jsonl"
    plan.out.mkdir(parents=True, exist_ok=True)
    done_before = resumed_sequences(journal, options.length) if options.resume else {}
    journal.write_text("".join(json.dumps(r.to_json()) + "\n" for group in done_before.values() for r in group))
    if done_before:
        log.warning("resuming: %d sequences already done", len(done_before))
    records: list[EpisodeRecord] = []
    try:
        def sample(query: EpisodesQuery) -> list[EpisodeSpec]:
            result = sampler.episodes(query)
            result.raise_for_error()
            return result.episodes

        for sequence in range(plan.episodes):
            for house in plan.houses:
                queries = plan_sequence(house, sequence, options.length, plan.seed, options.move_prob, sample)
                for policy in plan.policies:
                    for memory in modes:
                        kept = done_before.get((house.stem, sequence, policy, memory))
                        if kept is not None:
                            records += kept
                            continue
                        done = await run_sequence(queries, robots, policy, memory, plan.seed, plan.max_viewpoints,
                                                  plan.max_distance_m)
                        with journal.open("a") as out:
                            for record in done:
                                out.write(json.dumps(record.to_json()) + "\n")
                        records += done
                        log.warning("%s sequence %d %s memory %s: SPL %s", house.stem, sequence, policy,
                                    "on" if memory else "off", " ".join(f"{r.spl:.2f}" for r in done))
    finally:
        sampler.close()
        await stack.aclose()
    meta = {"command": command, "mode": "inprocess", "seed": plan.seed, "houses": [str(h) for h in plan.houses],
            "policies": list(plan.policies), "sequences_per_house": plan.episodes, "sequence_length": options.length,
            "memory": list(options.memory_modes), "move_prob": options.move_prob, "robots": options.robots,
            "wall_s": round(time.perf_counter() - started, 1)}
    summary = summarise(records)
    results = {"episodes": [r.to_json() for r in records], "summary": summary, "meta": meta}
    (plan.out / "results.json").write_text(json.dumps(results, indent=1) + "\n")
    (plan.out / "summary.md").write_text(summary_markdown(summary, meta))
    return results
