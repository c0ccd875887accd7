"""`make demo`: the main job on the embedded defaults.

Starts the five services (`lgr up`: Zenoh peers on loopback, in-memory stores, the embedding
ranker; on free ports of its own, so it runs beside any stack already up), waits until
`lgr status` reports all five healthy, runs a short evaluation of `lgr`, `lgr-fused` and
`random` on a bundled house through the services, prints the table and where the pictures are,
and stops everything. Under a minute on this 2-core machine.

    python scripts/demo.py [--episodes 10] [--out results/demo]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from lgr_cli.stack import LocalStack, private_env  # noqa: E402

HOUSE = REPO / "data" / "houses" / "procthor_kitchen_living_mq8.json"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--out", type=Path, default=REPO / "results" / "demo")
    parser.add_argument("--house", type=Path, default=HOUSE)
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    services_log = args.out / "services.log"
    started = time.perf_counter()
    print(f"demo: starting the five services (lgr up, insecure loopback mode: no TLS, no authentication, "
          f"this machine only; log in {services_log}) ...", flush=True)
    # Ports of its own, so the demo runs beside any `lgr up` already running.
    env = private_env()
    with LocalStack(env, log_path=services_log):
        print(f"demo: all five healthy after {time.perf_counter() - started:.0f} s; running the evaluation", flush=True)
        code = subprocess.call([sys.executable, "-m", "lgr_cli", "eval", "--mode", "services",
                                "--house", str(args.house), "--episodes", str(args.episodes),
                                "--policies", "lgr,lgr-fused,random", "--seed", "0", "--out", str(args.out),
                                "--pictures", "2"], env=env)
        print("demo: stopping the services", flush=True)
    print(f"demo: done in {time.perf_counter() - started:.0f} s; pictures of the final maps in {args.out / 'pictures'}")
    return code


if __name__ == "__main__":
    sys.exit(main())
