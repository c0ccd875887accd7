"""`lgr eval-ranker record|score`: the arguments of the offline ranking-quality study
(studies/ranking_quality.py, whose docstring is the command's help)."""

from __future__ import annotations

import argparse
import asyncio
import json
import logging
from collections.abc import Iterable
from pathlib import Path

from lgr_common.logs import setup_logging

from lgr_eval.episodes.sets import SETS, house_files
from lgr_eval.studies import ranking_quality

log = logging.getLogger(__name__)


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="lgr eval-ranker", description=ranking_quality.__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    rec = sub.add_parser("record", help="drive episodes in process and log every view request with the oracle's order")
    rec.add_argument("--house", action="append", default=[], type=Path)
    rec.add_argument("--set", choices=sorted(SETS), dest="house_set")
    rec.add_argument("--houses-dir", type=Path, default=Path("data/houses"))
    rec.add_argument("--generated-dir", type=Path, default=Path("results/houses"))
    rec.add_argument("--only", default="", help="comma-separated house ids of the set to keep (split a set over processes)")
    rec.add_argument("--episodes", type=int, default=5, help="per house")
    rec.add_argument("--seed", type=int, default=1)
    rec.add_argument("--policy", default="lgr-fused", help="POLICY[@RANKER][+NOISE] that drives (default lgr-fused)")
    rec.add_argument("--max-viewpoints", type=int, default=40)
    rec.add_argument("--out", type=Path, required=True, help="the log (JSON lines)")
    sco = sub.add_parser("score", help="score ranking variants against the oracle on logs")
    sco.add_argument("logs", nargs="+", type=Path)
    sco.add_argument("--variants", default="shipped,shuffled,embedding")
    sco.add_argument("--informative", action="store_true",
                     help="only requests where the oracle sees a reachable target in some view's sector")
    sco.add_argument("--truth", choices=ranking_quality.TRUTHS, default="oracle", help="what the variants are compared with")
    sco.add_argument("--requests", choices=sorted(ranking_quality.REQUESTS), default="all",
                     help="unseen: only requests with the target in no view and not on the map (the ones whose "
                          "ranking steers the robot: with a target on the map the navigator drives to it)")
    sco.add_argument("--json", type=Path, default=None, help="also write the rows here")
    args = parser.parse_args(argv)
    if args.command == "record":
        if args.house_set:
            args.house = [*house_files(args.house_set, args.generated_dir, args.houses_dir), *args.house]
        if args.only:
            keep = {h.strip() for h in args.only.split(",")}
            args.house = [h for h in args.house if h.stem in keep]
        if not args.house:
            parser.error("give --house FILE or --set tuning (and --only that matches)")
        if args.house_set == "report":
            log.warning("recording on the report set: nothing may be chosen on it")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    setup_logging("eval-ranker", "WARNING")
    if args.command == "record":
        count = asyncio.run(ranking_quality.record(args.house, args.episodes, args.seed, args.policy, args.out,
                                                   args.max_viewpoints))
        print(f"{count} requests logged to {args.out}")
        return 0
    records = [r for path in args.logs for r in ranking_quality.load(path)]
    rows = ranking_quality.score(records, [v.strip() for v in split_variants(args.variants)], args.informative,
                                 truth=args.truth, requests=args.requests)
    print(ranking_quality.table(rows))
    if args.json is not None:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


def split_variants(text: str) -> Iterable[str]:
    """Variants are separated by `;` or by `,` outside a variant's knob list (`a,b:k=1,j=2;c`)."""
    if ";" in text:
        return [t for t in text.split(";") if t.strip()]
    out: list[str] = []
    for part in text.split(","):
        if out and "=" in part and ":" in out[-1] and ":" not in part:
            out[-1] += "," + part
        else:
            out.append(part)
    return [t for t in out if t.strip()]
