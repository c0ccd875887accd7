"""`--mode services` loses no episode when the simulator service dies: `lgr up` restarts it and
the evaluator runs the episode it was in again from its reset, and every episode, that one
included, has the metrics of an in-process run of the same episodes."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from lgr_eval.measures.near_target import FIELDS as NEAR_FIELDS
from lgr_cli.stack import LocalStack

from tests.conftest import HOUSES

pytestmark = pytest.mark.slow
ARGS = ["--house", str(HOUSES / "procthor_kitchen_living_mq8.json"), "--episodes", "3", "--policies", "nearest",
        "--seed", "5", "--max-viewpoints", "4", "--pictures", "0"]
FAST = {"LGR_SIM_RENDERER": "tiny", "LGR_SIM_WIDTH": "64", "LGR_SIM_HEIGHT": "48", "LGR_SIM_VIEWS": "4"}


def eval_command(out: Path, mode: str) -> list[str]:
    return [sys.executable, "-m", "lgr_cli", "eval", *ARGS, "--out", str(out), "--mode", mode]


def metrics(out: Path) -> list[dict]:
    """Every field but the wall time and the in-process-only ground-truth measure (near_target.py)."""
    results = json.loads((out / "results.json").read_text())
    skip = {"wall_s", *NEAR_FIELDS}
    return [{k: v for k, v in e.items() if k not in skip} for e in results["episodes"]]


def simulator_pid(parent: int) -> int:
    """The simulator service `lgr up` (pid `parent`) runs now."""
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            argv = (entry / "cmdline").read_bytes().split(b"\0")
        except (OSError, IndexError, ValueError):
            continue
        if ppid == parent and b"lgr_cli" in argv and argv[-2:] == [b"simulator", b""]:
            return int(entry.name)
    raise LookupError("no simulator process under lgr up")


def test_a_simulator_killed_mid_run_is_restarted_and_its_episode_run_again(tmp_path, local_stack_env) -> None:
    env = {**local_stack_env, **FAST}
    reference = subprocess.run(eval_command(tmp_path / "inprocess", "inprocess"), env=env, capture_output=True,
                               text=True, timeout=600)
    assert reference.returncode == 0, reference.stderr[-3000:]
    out = tmp_path / "services"
    with LocalStack(env, log_path=tmp_path / "services.log") as stack:
        run = subprocess.Popen(eval_command(out, "services"), env=env, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
        journal = out / "episodes.jsonl"
        deadline = time.monotonic() + 300
        while not (journal.is_file() and journal.read_text().strip()) and run.poll() is None:
            assert time.monotonic() < deadline, "no episode finished"
            time.sleep(0.2)
        os.kill(simulator_pid(stack.process.pid), signal.SIGKILL)  # the next episode has just begun
        stdout, stderr = run.communicate(timeout=600)
    assert run.returncode == 0, stderr[-3000:]
    assert "lost a service" in stderr
    assert "simulator" in (tmp_path / "services.log").read_text().split("restart #1")[0].splitlines()[-1]
    assert not [e for e in metrics(out) if e["error"]]
    assert re.findall(r"episode (\S+)-nearest lost a service", stderr)
    # The episode run again has the metrics of an undisturbed run, like every other.
    assert metrics(out) == metrics(tmp_path / "inprocess")
