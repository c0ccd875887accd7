"""`lgr perception eval` and `lgr perception dataset`: the arguments of the perception studies
(studies/perception.py, studies/perception_dataset.py, whose docstrings are the commands' help).
`lgr perception train` is the perception package's own command (lgr_perception.learned.cli)."""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

from lgr_common.errors import LgrError
from lgr_perception import NOISE_PRESETS, LearnedConfig, PerceptionConfig, noise_preset

from lgr_eval.episodes.sets import SETS, generated_house, generated_id, house_files
from lgr_eval.studies import perception, perception_dataset


def eval_main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="lgr perception eval", description=perception.__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--house", type=Path, action="append", default=[],
                        help="a ProcTHOR house JSON file (repeatable: one report pooled over them)")
    parser.add_argument("--set", choices=sorted(SETS), help="add the houses of an evaluation set (report: held out)")
    parser.add_argument("--generated-dir", type=Path, default=Path(".cache/houses"),
                        help="where the set's generated houses are written")
    parser.add_argument("--samples", type=int, default=20, help="robot positions to sample (default 20)")
    parser.add_argument("--seed", type=int, default=0, help="seeds the positions and the detector's noise")
    parser.add_argument("--noise", choices=sorted(NOISE_PRESETS), default="default",
                        help="the noise model preset (default: default)")
    parser.add_argument("--detector", default="semantic", help="the detector to evaluate (default: semantic)")
    parser.add_argument("--weights", type=Path, default=None,
                        help="the learned detector's weights file (default: the shipped ones)")
    parser.add_argument("--min-score", type=float, default=0.5, help="the learned detector's lowest score (default 0.5)")
    parser.add_argument("--grouping", choices=["class", "objects"], default=None,
                        help="the learned detector's instance grouping (default: its default)")
    parser.add_argument("--fit-noise", action="store_true",
                        help="also fit the semantic detector's error model to this detector's errors")
    args = parser.parse_args(argv)
    if args.samples < 1 or args.seed < 0:
        parser.error("--samples must be >= 1 and --seed >= 0")
    for house in args.house:
        if not house.is_file():
            parser.error(f"--house {house}: no such file")
    houses = list(args.house) + (house_files(args.set, args.generated_dir) if args.set else [])
    if not houses:
        parser.error("give --house FILE or --set NAME")
    learned = LearnedConfig(weights=str(args.weights) if args.weights else "", min_score=args.min_score,
                            **({"grouping": args.grouping} if args.grouping else {}))
    config = PerceptionConfig(detector=args.detector, seed=args.seed, noise=noise_preset(args.noise), learned=learned)
    try:
        report = perception.evaluate_houses(houses, args.samples, args.seed, config, fit_noise=args.fit_noise)
    except (LgrError, ValueError) as exc:
        print(f"lgr perception eval: {exc}", file=sys.stderr)
        return 1
    print(json.dumps(report, indent=2))
    return 0


def dataset_main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="lgr perception dataset", description=perception_dataset.__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--house", type=Path, action="append", default=[], help="a house JSON file (repeatable)")
    parser.add_argument("--set", choices=["tuning"], help="add every house of the tuning set")
    parser.add_argument("--generated", default="", help="generator seeds to add, e.g. 100-139,150")
    parser.add_argument("--views-per-house", type=int, default=40)
    parser.add_argument("--target-views", type=int, default=0,
                        help="views per house aimed at the six ObjectNav targets, 0.8-3 m away (default 0)")
    parser.add_argument("--seed", type=int, default=0, help="seeds the positions and headings")
    parser.add_argument("--cache", type=Path, default=Path(".cache/houses"), help="where generated houses are written")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    if min(args.views_per_house, args.target_views, args.seed) < 0 or args.views_per_house + args.target_views < 1:
        parser.error("--views-per-house, --target-views and --seed must be >= 0, with at least one view per house")
    logging.basicConfig(level=logging.WARNING)
    try:
        seeds = perception_dataset.parse_seeds(args.generated)
    except ValueError:
        parser.error(f"--generated {args.generated!r}: expected seeds like 100-139,150")
    report_seeds = set(SETS["report"].generated) & set(seeds)
    if report_seeds:
        parser.error(f"--generated: seeds {sorted(report_seeds)} make report houses")
    sources: dict[str, str] = {}
    houses = list(args.house)
    for path in houses:
        if not path.is_file():
            parser.error(f"--house {path}: no such file")
    if args.set:
        houses += house_files(args.set, args.cache)
    for s in seeds:
        houses.append(generated_house(s, args.cache))
        sources[generated_id(s)] = f"generator seed {s}"
    if not houses:
        parser.error("no houses: give --house, --set tuning or --generated")
    unique = list(dict.fromkeys(p.resolve() for p in houses))
    try:
        manifest = perception_dataset.build(unique, args.views_per_house, args.seed, args.out, sources, args.target_views)
    except ValueError as exc:
        print(f"lgr perception dataset: {exc}", file=sys.stderr)
        return 1
    print(json.dumps({k: manifest[k] for k in ("views", "seconds")} | {"houses": len(manifest["houses"])}))
    return 0
