"""In-process evaluation throughput of this tree against another revision, in the same session:
`python benchmarks/against.py REV [--pairs N]`.

A one-off run of `bench_eval.py` swings by ±10 % on this machine from one minute to the next, more
than the 10 % a change may cost (issue 17 keeps in-process episodes/minute ≥ 0.9× the code
before). So the two trees take turns: REV is checked out into a temporary git worktree, and each
pair runs `bench_eval`'s in-process evaluation (5 episodes × random, lgr-fused, seed 1) first on
REV, then on this tree, both with this tree's virtual environment (the code is picked by
PYTHONPATH), after one unrecorded run of each (a fresh worktree has no numba compile
cache yet). It logs each run on stderr, then prints two JSON lines: this tree's mean episodes
per minute against REV's (`ratio`), with the mean per-pair ratio and its 95 % bootstrap interval,
for the whole run and for the episodes after the first (the first one starts the stack).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.common import emit, log  # noqa: E402
from lgr_eval.results.report import bootstrap_ci  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
RUN = """
import json, sys, tempfile
from pathlib import Path
from benchmarks import bench_eval
from lgr_cli.stack import private_env
with tempfile.TemporaryDirectory() as tmp:
    results = bench_eval.evaluate(Path(tmp) / "inprocess", "inprocess", private_env())
    # episodes.jsonl is in the order they ran (--jobs 1): the first one started the stack
    walls = [json.loads(line)["wall_s"] for line in (Path(tmp) / "inprocess" / "episodes.jsonl").read_text().splitlines()]
print(json.dumps({"episodes_per_minute": results["meta"]["episodes_per_minute"], "walls": walls}))
"""


def run_tree(tree: Path) -> dict:
    """bench_eval's in-process evaluation on the code of `tree` (this tree's interpreter)."""
    paths = [str(p) for p in sorted((tree / "libs").iterdir()) + sorted((tree / "services").iterdir()) if p.is_dir()]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tree), *paths])}
    started = time.monotonic()
    out = subprocess.run([sys.executable, "-c", RUN], cwd=tree, env=env, capture_output=True, text=True, check=False)
    if out.returncode != 0:
        raise RuntimeError(f"the evaluation on {tree} failed:\n{out.stderr[-3000:]}")
    result = json.loads(out.stdout.strip().splitlines()[-1])
    result["total_s"] = round(time.monotonic() - started, 2)
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("rev", help="the git revision to compare with (e.g. the commit before a change)")
    parser.add_argument("--pairs", type=int, default=6, help="alternating runs of each tree (default 6)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        other = Path(tmp) / "rev"
        subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", str(other), args.rev],
                       check=True, capture_output=True)
        try:
            runs: dict[str, list[dict]] = {"rev": [], "this": []}
            for tree in (other, REPO):  # unrecorded: fills numba's compile cache and the file cache
                run_tree(tree)
            for i in range(args.pairs):
                for name, tree in (("rev", other), ("this", REPO)):
                    result = run_tree(tree)
                    runs[name].append(result)
                    log(json.dumps({"pair": i, "tree": name, **result}))
        finally:
            subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(other)], check=False)
    pairs = list(zip(runs["rev"], runs["this"]))
    measures = (
        ("eval_inprocess_episodes_per_minute_against_rev", "episodes/min", lambda r: r["episodes_per_minute"]),
        ("eval_inprocess_steady_episodes_per_minute_against_rev", "episodes/min",
         lambda r: 60.0 * (len(r["walls"]) - 1) / sum(r["walls"][1:])),  # the episodes after the first
    )
    for name, unit, value in measures:
        ratios = [value(this) / value(rev) for rev, this in pairs]
        mean, (low, high) = float(np.mean(ratios)), bootstrap_ci(ratios)
        emit(name, float(np.mean([value(this) for _, this in pairs])), unit, f"{args.rev}, alternating turns",
             float(np.mean([value(rev) for rev, _ in pairs])), per_pair_ratio=round(mean, 3),
             per_pair_ratio_ci95=[round(low, 3), round(high, 3)], pairs=args.pairs)


if __name__ == "__main__":
    main()
