"""`lgr eval`: run ObjectNav episodes and write `results.json` and `summary.md` (DESIGN §4, §7).

    lgr eval --house data/houses/procthor_4room_mq1.json --episodes 50 \\
             --policies random,nearest,lgr,lgr-fused --seed 0 --out results/run1 [--mode inprocess] [--jobs 2]

    lgr eval --set report --episodes 50 --policies random,lgr-fused,lgr-fused@oracle,lgr-fused@shuffled+perfect \\
             --seed 0 --out results/report --jobs 2 --resume

`--set tuning|report|tuning-branching|report-branching` picks the protocol's fixed house sets
(`episodes/sets.py`; `--targets` and `--min-geodesic` narrow the episodes); a policy may name
the ranker behind it and the perception noise (`POLICY[@RANKER][+NOISE]`, `bounds/variants.py`; the
evaluation-only rankers are in `bounds/rankers.py`); `--profile paper` runs the paper's choices.
Success is Habitat's: the robot's own stop within 1.0 m of an instance (DESIGN §7).

Episodes come from the simulator's sampler (seeded, geodesic start-target distance >= 3 m), the
same set for every policy, each with its stratum (`lgr_simulator.strata`: summary.md reports SPL
per stratum and per target group). Each is: reset the simulator, let the navigator drive, judge with the
simulator's ground truth. `--mode inprocess` runs the services themselves in this process, on a LoopbackBus (J worker
processes with `--jobs J`, or Ray tasks on a cluster with `--executor ray`: `executors/ray_cluster.py`);
`--mode services` drives the running services (`lgr up`) with J robots at once. All give the
same metrics for the same seed (wall time aside). `--houses-from DIR|GLOB` adds a folder of
house JSONs, skipping those that fail `lgr house check` (`episodes/houses.py`).
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import logging
import os
import shlex
import sys
import time
from pathlib import Path

from lgr_common.errors import LgrError
from lgr_common.logs import setup_logging
from lgr_common.settings import LgrSettings

from lgr_cli.configuration import load_service_settings

from lgr_eval.backends.recording import EvalRecording
from lgr_eval.bounds.rankers import RANKER_ALIASES, RANKERS, ranker_name
from lgr_eval.bounds.variants import PROFILE_ENV, PROFILES, noises, parse_variant
from lgr_eval.episodes.houses import houses_from
from lgr_eval.episodes.journal import Journal
from lgr_eval.episodes.plan import Plan, RayOptions, make_tasks
from lgr_eval.episodes.progress import Progress
from lgr_eval.episodes.sets import SETS, house_files
from lgr_eval.executors.base import Executor
from lgr_eval.results.report import sort_records, summary_markdown, write_results

log = logging.getLogger(__name__)
POLICIES = "random,nearest,lgr,lgr-fused"
DEFAULT_MIN_GEODESIC_M = 3.0
"""The protocol's least start-target geodesic (Plan.min_geodesic_m's default)."""


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    """The arguments, checked, with `memory_modes`, `policy_list` (the variants), `compare_pairs`,
    `house` (each house once), `checked_houses` (those of `--houses-from`) and `target_types`
    (`--targets` as ProcTHOR types, or None) added."""
    parser = _parser()
    args = parser.parse_args(argv)
    args.memory_modes = [m.strip() for m in args.memory.split(",") if m.strip()]
    if args.sequence:
        _check_sequence(parser, args)
    if (args.rerun is not None or args.record is not None) and args.mode == "inprocess" and args.jobs > 1:
        parser.error("--rerun and --record record in-process episodes with --jobs 1 only (or use --mode services)")
    _check_executor(parser, args)
    args.policy_list = _variants(parser, args)
    args.compare_pairs = _compare_pairs(parser, args)
    if args.mode == "services" and args.profile != "default":
        parser.error("--profile needs --mode inprocess (services read their own settings)")
    if args.episodes < 1 or args.jobs < 1:
        parser.error("--episodes and --jobs must be >= 1")
    if args.recycle_every < 0:
        parser.error("--recycle-every must be >= 0")
    if not args.episode_timeout > 0:
        parser.error("--episode-timeout must be > 0")
    args.target_types = _targets(parser, args)
    args.house, args.checked_houses = _houses(parser, args)
    if args.houses_from and args.mode == "services":
        try:
            import lgr_simulator  # noqa: F401  (`lgr house check` runs here)
        except ImportError:
            parser.error("--houses-from checks the houses with the simulator package: pip install lgr-simulator")
    return args


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="lgr eval", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--house", action="append", default=[], type=Path, help="ProcTHOR house JSON (repeatable)")
    parser.add_argument("--houses-from", action="append", default=[], metavar="DIR|GLOB",
                        help="every house JSON of a folder (or a glob; repeatable); those that fail "
                             "`lgr house check` are skipped and listed (houses.py)")
    parser.add_argument("--set", choices=sorted(SETS), dest="house_set",
                        help="a fixed house set of the protocol (tuning, report, tuning-branching, "
                             "report-branching; navigator README)")
    parser.add_argument("--houses-dir", type=Path, default=Path("data/houses"), help="where the set's real houses are")
    parser.add_argument("--generated-dir", type=Path, default=Path("results/houses"),
                        help="where the set's generated houses are written (once, from their seeds)")
    parser.add_argument("--ranker", choices=(*RANKERS, *RANKER_ALIASES), default="service",
                        help="the ranker behind every policy that names none (service: the real one; "
                             "oracle, shuffled, frontier, room-in-view (old name room-oracle), room-ceiling, room-searched: "
                             "evaluation bounds, in-process only)")
    parser.add_argument("--perception", choices=noises(), default=None,
                        help="perception noise preset of every policy that names none (default: LGR_PERCEPTION_NOISE)")
    parser.add_argument("--profile", choices=sorted(PROFILES), default="default",
                        help="core settings of the run: default, the paper's choices, or knowledge (issue 32; navigator README)")
    parser.add_argument("--episodes", type=int, default=10, help="episodes per house (default 10)")
    parser.add_argument("--targets", default=None, metavar="A,B,...",
                        help="draw targets from these object types only (types or labels, e.g. bed,toilet,sofa; "
                             "default: every target type the house holds)")
    parser.add_argument("--min-geodesic", type=float, default=DEFAULT_MIN_GEODESIC_M, metavar="M",
                        help=f"least geodesic start-target distance in metres (default {DEFAULT_MIN_GEODESIC_M:g})")
    parser.add_argument("--policies", default=POLICIES, help=f"comma-separated (default {POLICIES})")
    parser.add_argument("--seed", type=int, default=0, help="episode sampling and policy seed")
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--mode", choices=("inprocess", "services"), default="inprocess")
    parser.add_argument("--jobs", type=int, default=1, help="episodes in parallel (worker processes or robots)")
    parser.add_argument("--executor", choices=("local", "ray"), default="local",
                        help="inprocess: where episodes run: local worker processes (default), or Ray tasks "
                             "(pip install 'lgr-eval[ray]'; executors/ray_cluster.py)")
    parser.add_argument("--ray-address", metavar="ADDR", default=None,
                        help="--executor ray: the cluster to join (default RAY_ADDRESS, else a private one "
                             "on this machine with --jobs CPUs)")
    parser.add_argument("--ray-retries", type=int, default=3, metavar="N",
                        help="--executor ray: runs of a task whose worker or node died (default 3)")
    parser.add_argument("--ray-task-timeout", type=float, default=1800.0, metavar="S",
                        help="--executor ray: an episode with no result S seconds after submission is "
                             "cancelled and recorded as an error (default 1800)")
    parser.add_argument("--ray-batch", type=int, default=0, metavar="N",
                        help="--executor ray: episodes of one house per Ray task (default 0: auto, whole "
                             "houses when there are many)")
    parser.add_argument("--compare", default="", metavar="A:B,...",
                        help="also the paired SPL difference of policy A against policy B (both in --policies), "
                             "per house and overall, in summary.md and results.json (\"compared\")")
    parser.add_argument("--pictures", type=int, default=2, help="episodes per house and policy drawn as PNG")
    parser.add_argument("--max-viewpoints", type=int, default=40)
    parser.add_argument("--max-distance", type=float, default=200.0, help="metres")
    parser.add_argument("--recycle-every", type=int, default=0, metavar="N",
                        help="inprocess, --jobs > 1: replace each worker process after N episodes (default 0: never)")
    parser.add_argument("--episode-timeout", type=float, default=900.0, metavar="S",
                        help="inprocess, --jobs > 1: a worker still on one episode after S seconds is killed and "
                             "the episode run again, an error after 3 tries (default 900)")
    parser.add_argument("--resume", action="store_true",
                        help="keep the records of DIR/episodes.jsonl and run only the missing episodes")
    parser.add_argument("--rerun", metavar="SINK", default=None,
                        help="record every episode for Rerun: FILE.rrd (open with `rerun FILE.rrd`), "
                             "or a live viewer (rerun+http://HOST:PORT/proxy, web, spawn)")
    parser.add_argument("--record", metavar="FILE.mcap", type=Path, default=None,
                        help="record every message of every episode into an MCAP file (lgr replay, lgr contact-sheet)")
    parser.add_argument("--sequence", type=int, default=0, metavar="N",
                        help="MRID: E sequences of N queries per house (sequences.py); 0: single episodes")
    parser.add_argument("--memory", default="on,off",
                        help="--sequence: MRID memory on, off, or both (on,off; the default) on the same queries")
    parser.add_argument("--move-prob", type=float, default=0.0, metavar="P",
                        help="--sequence: each object moves to another plausible place with probability P between queries")
    parser.add_argument("--robots", type=int, default=1, help="--sequence: robots taking turns (sharing the memory)")
    parser.add_argument("--log-level", default="WARNING")
    return parser


def _check_sequence(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    if args.sequence < 1 or args.robots < 1 or not 0 <= args.move_prob <= 1:
        parser.error("--sequence and --robots must be >= 1, --move-prob in [0, 1]")
    if not args.memory_modes or any(m not in ("on", "off") for m in args.memory_modes):
        parser.error(f"--memory: on, off or on,off (got {args.memory!r})")
    if args.mode != "inprocess" or args.jobs != 1 or args.rerun or args.record or args.compare:
        parser.error("--sequence runs in process, one job, without --rerun, --record or --compare")


def _variants(parser: argparse.ArgumentParser, args: argparse.Namespace) -> list[str]:
    """`--policies` as variant names (bounds/variants.py), each once, `--ranker` and
    `--perception` given to those that name none."""
    from lgr_navigator.policies import POLICIES as KNOWN

    names: list[str] = []
    for spec in (p.strip() for p in args.policies.split(",")):
        if not spec:
            continue
        try:
            variant = parse_variant(spec, set(KNOWN))
        except ValueError as exc:
            parser.error(str(exc))
        if "@" not in spec and args.ranker != "service":
            variant = dataclasses.replace(variant, ranker=ranker_name(args.ranker))
        if "+" not in spec and args.perception is not None:
            variant = dataclasses.replace(variant, noise=args.perception)
        if args.mode == "services" and variant.in_process_only:
            parser.error(f"{variant.name}: rankers and noise presets per policy need --mode inprocess")
        if variant.name not in names:
            names.append(variant.name)
    if not names:
        parser.error(f"no policy; choose from {sorted(KNOWN)}")
    return names


def _targets(parser: argparse.ArgumentParser, args: argparse.Namespace) -> tuple[str, ...] | None:
    """`--targets` as ProcTHOR types (a type or its plain-words label, each once), None when not
    given; and `--min-geodesic` checked. The sequences study samples its own queries."""
    from lgr_common.vocabulary import LABELS, type_of

    if args.min_geodesic < 0:
        parser.error(f"--min-geodesic must be >= 0 (got {args.min_geodesic:g})")
    if args.sequence and (args.targets is not None or args.min_geodesic != DEFAULT_MIN_GEODESIC_M):
        parser.error("--targets and --min-geodesic choose single episodes (not --sequence)")
    if args.targets is None:
        return None
    types: list[str] = []
    for name in (t.strip() for t in args.targets.split(",")):
        if not name:
            continue
        object_type = name if name in LABELS else type_of(name)
        if object_type is None:
            parser.error(f"--targets: unknown object {name!r} (a ProcTHOR type such as Toilet, or its label: toilet)")
        if object_type not in types:
            types.append(object_type)
    if not types:
        parser.error("--targets: give at least one object type (e.g. bed,toilet,sofa)")
    return tuple(types)


def _compare_pairs(parser: argparse.ArgumentParser, args: argparse.Namespace) -> list[tuple[str, str]]:
    pairs = []
    for pair in (p.strip() for p in args.compare.split(",") if p.strip()):
        a, sep, b = pair.partition(":")
        if not sep or a not in args.policy_list or b not in args.policy_list or a == b:
            parser.error(f"--compare {pair!r}: A:B with two different policies of the run "
                         f"({', '.join(args.policy_list)})")
        pairs.append((a, b))
    return pairs


def _houses(parser: argparse.ArgumentParser, args: argparse.Namespace) -> tuple[list[Path], set[Path]]:
    """The houses of `--set`, `--house` and `--houses-from`, each once and with ids of their own;
    and those of `--houses-from` (checked at the start of the run, skipped when they fail)."""
    houses = list(args.house)
    if args.house_set:
        try:
            houses = [*house_files(args.house_set, args.generated_dir, args.houses_dir), *houses]
        except FileNotFoundError as exc:
            parser.error(str(exc))
    checked: set[Path] = set()
    for spec in args.houses_from:
        try:
            found = houses_from(spec)
        except FileNotFoundError as exc:
            parser.error(str(exc))
        checked.update(found)
        houses.extend(found)
    if not houses:
        parser.error("give --house FILE (repeatable), --houses-from DIR|GLOB or --set NAME")
    for house in houses:
        if not house.is_file():
            parser.error(f"no such house file: {house}")
    unique: dict[Path, Path] = {}  # one house given twice (a set's and --house) runs once
    for house in houses:
        unique.setdefault(house.resolve(), house)
    stems: dict[str, Path] = {}
    for house in unique.values():
        if stems.setdefault(house.stem, house) != house:
            parser.error(f"two houses with the id {house.stem!r}: {stems[house.stem]} and {house}")
    return list(unique.values()), checked


def _check_executor(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    if args.executor == "local":
        if args.ray_address is not None:
            parser.error("--ray-address needs --executor ray")
        return
    if args.mode != "inprocess":
        parser.error("--executor ray runs --mode inprocess episodes (the services scale by their own workers)")
    if args.rerun is not None or args.record is not None:
        parser.error("--rerun and --record need --executor local")
    if args.ray_retries < 0 or args.ray_task_timeout <= 0 or args.ray_batch < 0:
        parser.error("--ray-retries and --ray-batch must be >= 0 and --ray-task-timeout > 0")
    try:
        import ray  # noqa: F401
    except ImportError:
        parser.error("--executor ray needs Ray: pip install 'lgr-eval[ray]'")


def plan(args: argparse.Namespace) -> Plan:
    """The checked arguments as what the executors run."""
    ray = None
    if args.executor == "ray":
        ray = RayOptions(args.ray_address, args.ray_retries, args.ray_task_timeout, args.ray_batch)
    return Plan(houses=tuple(args.house), episodes=args.episodes, policies=tuple(args.policy_list), seed=args.seed,
                out=args.out, checked_houses=frozenset(args.checked_houses), jobs=args.jobs, pictures=args.pictures,
                max_viewpoints=args.max_viewpoints, max_distance_m=args.max_distance,
                recycle_every=args.recycle_every, episode_timeout_s=args.episode_timeout, ray=ray,
                targets=args.target_types,
                min_geodesic_m=args.min_geodesic)


def executor(plan: Plan, mode: str, recording: EvalRecording | None) -> Executor:
    """The executor of `--mode` and `--executor` (built in the running loop: a bus opens there)."""
    if mode == "services":
        from lgr_eval.executors import inline

        return inline.services(plan.jobs, recording)
    if plan.ray is not None:
        from lgr_eval.executors.ray_cluster import RayCluster

        return RayCluster(plan.ray)
    if plan.jobs == 1:
        from lgr_eval.executors import inline

        return inline.in_process(recording)
    from lgr_eval.executors.pool import Pool

    return Pool()


async def run(plan: Plan, mode: str, progress: Progress, recording: EvalRecording | None) -> tuple[list[Path], dict]:
    """Sample, then run every episode not yet journaled; returns the houses that ran and what
    the executor reported (with the houses skipped), for the meta."""
    chosen = executor(plan, mode, recording)
    try:
        sampled = await chosen.sample(plan)
        tasks = progress.start(make_tasks(plan, sampled.episodes))
        extra = await chosen.run(plan, tasks, progress)
    finally:
        await chosen.aclose()
    return sampled.houses, {**extra, **({"skipped_houses": sampled.skipped} if sampled.skipped else {})}


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    # Before any work or output: the whole configuration of what this run drives (SettingsError).
    if args.mode == "inprocess":
        load_service_settings()
    else:
        LgrSettings.load()
    setup_logging("eval", args.log_level)
    os.environ[PROFILE_ENV] = args.profile  # read by every in-process stack, workers included
    command = "lgr eval " + " ".join(shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:]))
    if args.sequence:
        from lgr_eval.studies import sequences

        options = sequences.SequenceOptions(args.sequence, tuple(args.memory_modes), args.move_prob, args.robots,
                                            args.resume)
        try:
            results = asyncio.run(sequences.run(plan(args), options, command))
        except LgrError as exc:
            print(f"lgr eval: {exc.message}", file=sys.stderr)
            return 1
        print(sequences.summary_markdown(results["summary"], results["meta"]))
        print(f"results: {args.out / 'results.json'}\nsummary: {args.out / 'summary.md'}")
        return 0
    journal = Journal(args.out / "episodes.jsonl", args.resume)
    progress = Progress(journal, args.policy_list)
    started = time.perf_counter()
    recording = None
    if args.rerun is not None or args.record is not None:
        recording = EvalRecording(args.rerun, args.record)
    try:
        houses, extra = asyncio.run(run(plan(args), args.mode, progress, recording))
    except LgrError as exc:
        print(f"lgr eval: {exc.message}", file=sys.stderr)
        return 1
    finally:
        progress.close()
        if recording is not None:
            for line in recording.close():
                print(line)
    wall_s = time.perf_counter() - started
    records = progress.records()
    ran, resumed = progress.ran, len(records) - progress.ran
    meta = {"command": command, "mode": args.mode, "executor": args.executor, "seed": args.seed, "jobs": args.jobs,
            "set": args.house_set, "profile": args.profile,
            "targets": list(args.target_types) if args.target_types else None, "min_geodesic_m": args.min_geodesic,
            "houses": [str(h) for h in houses], "policies": args.policy_list, "episodes_per_house": args.episodes,
            "wall_s": round(wall_s, 1), "episodes_run": ran, "resumed": resumed,
            "episodes_per_minute": round(ran / wall_s * 60, 2) if wall_s and ran else None, **extra}
    results = write_results(args.out, sort_records(records, args.policy_list), meta, args.compare_pairs)
    print(summary_markdown(results["summary"], meta, results["paired_vs_random"], results["near_target"],
                           results.get("compared"), results.get("strata")))
    pictures = sorted((args.out / "pictures").glob("*.png")) if (args.out / "pictures").is_dir() else []
    print(f"results: {args.out / 'results.json'}\nsummary: {args.out / 'summary.md'}")
    if pictures:
        print(f"pictures: {len(pictures)} PNG in {args.out / 'pictures'}")
    skipped = extra.get("skipped_houses", [])
    if skipped:
        print(f"lgr eval: skipped {len(skipped)} houses that fail `lgr house check` (results.json "
              f"meta.skipped_houses):", file=sys.stderr)
        for house in skipped:
            print(f"  {house['house']}: {house['problem']}", file=sys.stderr)
    errors = sum(1 for r in records if r.error)
    if errors:
        print(f"lgr eval: {errors} of {len(records)} episodes ended with an error (see results.json)", file=sys.stderr)
    return 0
