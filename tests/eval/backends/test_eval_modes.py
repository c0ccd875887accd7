"""`lgr eval --mode inprocess` and `--mode services` give identical results.json metrics (wall
time aside) for the same seed, end to end: the services on a LoopbackBus in the evaluator's
process, or as the processes of `lgr up` (ports of this test) over Zenoh, with two robots at once
in services mode, the evaluator importing only what its image has (tests/eval/evaluator_image.py).
The fast in-process check of the same equality is test_eval_inprocess.py."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from lgr_eval.measures.near_target import FIELDS as NEAR_FIELDS
from lgr_cli.stack import LocalStack

from tests.conftest import HOUSES, REPO

pytestmark = pytest.mark.slow
ARGS = ["--house", str(HOUSES / "procthor_kitchen_living_mq8.json"), "--episodes", "2",
        "--policies", "lgr-fused,random", "--seed", "3", "--pictures", "1"]
FAST = {"LGR_SIM_RENDERER": "tiny", "LGR_SIM_WIDTH": "64", "LGR_SIM_HEIGHT": "48", "LGR_SIM_VIEWS": "4"}


EVALUATOR_IMAGE = REPO / "tests" / "eval" / "evaluator_image.py"


def evaluate(out, mode: str, env: dict[str, str], jobs: int = 1) -> dict:
    # In services mode, as in its image: no service package but the navigator's can be imported.
    lgr = [sys.executable, *(["-m", "lgr_cli"] if mode == "inprocess" else [str(EVALUATOR_IMAGE)])]
    run = subprocess.run([*lgr, "eval", *ARGS, "--out", str(out), "--mode", mode, "--jobs", str(jobs)],
                         env=env, capture_output=True, text=True, timeout=600, cwd=REPO)
    assert run.returncode == 0, run.stderr[-3000:]
    assert "| lgr-fused |" in run.stdout  # the table
    assert "lgr eval: 100%" in run.stderr  # the progress bar
    (out / "stderr.log").write_text(run.stderr)
    return json.loads((out / "results.json").read_text())


def retried(out) -> list[str]:
    """The evaluator's lines about episodes it ran again (a lost service: a timeout under load)."""
    return [line for line in (out / "stderr.log").read_text().splitlines() if "lost a service" in line]


def metrics(results: dict) -> list[dict]:
    """Every field but the wall time and the in-process-only ground-truth measure (near_target.py)."""
    skip = {"wall_s", *NEAR_FIELDS}
    return [{k: v for k, v in e.items() if k not in skip} for e in results["episodes"]]


def test_inprocess_and_services_give_identical_metrics(tmp_path, local_stack_env) -> None:
    env = {**local_stack_env, **FAST}  # small renders: what is compared is the wiring, not the pixels
    inprocess = evaluate(tmp_path / "inprocess", "inprocess", env)
    with LocalStack(env, log_path=tmp_path / "services.log"):
        services = evaluate(tmp_path / "services", "services", env, jobs=2)
    assert len(inprocess["episodes"]) == 4
    assert all(e["error"] is None for e in inprocess["episodes"] + services["episodes"])
    assert metrics(services) == metrics(inprocess), retried(tmp_path / "services")
    # The ground-truth measure is in-process only: set there, None over the services.
    assert all(e["left_near"] is not None for e in inprocess["episodes"])
    assert all(e[f] is None for e in services["episodes"] for f in NEAR_FIELDS)
    assert {h: {p: (c["spl"], c["n"]) for p, c in cells.items()} for h, cells in services["summary"].items()} == \
        {h: {p: (c["spl"], c["n"]) for p, c in cells.items()} for h, cells in inprocess["summary"].items()}
    for mode in ("inprocess", "services"):
        pictures = sorted((tmp_path / mode / "pictures").glob("*.png"))
        assert len(pictures) == 2 and all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in pictures)
