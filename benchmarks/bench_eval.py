"""Evaluation throughput: episodes per minute in `--mode inprocess`, and the
`services`/`inprocess` wall-time ratio on the same episodes (target < 1.5).

Runs `lgr eval` itself (as a user would) on the bundled kitchen/living house; the services run
under `lgr up` on ports of their own. The ratio compares the summed per-episode wall times of the
same episodes, leaving out each mode's first episode (in-process it loads the language model,
which the services load at start-up).
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.common import emit, log  # noqa: E402
from lgr_cli.stack import LocalStack, private_env  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
HOUSE = REPO / "data" / "houses" / "procthor_kitchen_living_mq8.json"
EPISODES, POLICIES = 5, "random,lgr-fused"


def evaluate(out: Path, mode: str, env: dict[str, str]) -> dict:
    run = subprocess.run([sys.executable, "-m", "lgr_cli", "eval", "--house", str(HOUSE), "--episodes", str(EPISODES),
                          "--policies", POLICIES, "--seed", "1", "--out", str(out), "--mode", mode, "--pictures", "0"],
                         env=env, capture_output=True, text=True, check=False)
    if run.returncode != 0:
        raise RuntimeError(f"lgr eval --mode {mode} failed:\n{run.stderr[-3000:]}")
    return json.loads((out / "results.json").read_text())


def steady_wall(results: dict) -> dict[tuple[str, str], float]:
    records = results["episodes"]
    first = min(records, key=lambda r: (r["episode"], r["policy"] != POLICIES.split(",")[0]))
    return {(r["episode"], r["policy"]): r["wall_s"] for r in records if r is not first}


def main() -> None:
    env = private_env()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        inprocess = evaluate(tmp / "inprocess", "inprocess", env)
        emit("eval_inprocess_episodes_per_minute", inprocess["meta"]["episodes_per_minute"], "episodes/min",
             episodes=len(inprocess["episodes"]))
        log("starting the services for --mode services ...")
        with LocalStack(env, log_path=tmp / "services.log"):
            services = evaluate(tmp / "services", "services", env)
        ours, peer = steady_wall(services), steady_wall(inprocess)
        common = sorted(set(ours) & set(peer))
        emit("eval_services_over_inprocess_wall", sum(ours[k] for k in common), "s", "inprocess",
             sum(peer[k] for k in common), episodes=len(common))


if __name__ == "__main__":
    main()
