"""A wrong `LGR_*` setting stops every `lgr` command before it starts work: exit 2 and one line
on stderr naming the variable, its value and the accepted values (issue 12)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from lgr_cli.stack import private_env

REPO = Path(__file__).resolve().parents[2]
HOUSE = REPO / "data" / "houses" / "procthor_4room_mq1.json"
LGR = [sys.executable, "-m", "lgr_cli"]
TIMEOUT_S = 120
"""Generous: a command that started its work (a pool, a service, a supervisor) would run past
it, and the test fails on the timeout instead of hanging."""


def lgr(args: list[str], **env: str) -> subprocess.CompletedProcess:
    environment = {**private_env(), **env}
    process = subprocess.Popen(LGR + args, env=environment, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               stdin=subprocess.DEVNULL, text=True, start_new_session=True)
    try:
        out, err = process.communicate(timeout=TIMEOUT_S)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        out, err = process.communicate()
        pytest.fail(f"lgr {' '.join(args)} started its work despite the wrong setting:\n{err[-2000:]}")
    return subprocess.CompletedProcess(process.args, process.returncode, out, err)


def the_line(result: subprocess.CompletedProcess, variable: str) -> str:
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr, result.stderr
    lines = [line for line in result.stderr.splitlines() if variable in line]
    assert len(lines) == 1, result.stderr
    return lines[0]


def test_eval_refuses_a_detector_that_is_a_noise_preset_before_the_pool_starts(tmp_path):
    out = tmp_path / "run"
    result = lgr(["eval", "--house", str(HOUSE), "--episodes", "2", "--policies", "random", "--jobs", "2",
                  "--out", str(out)], LGR_PERCEPTION_DETECTOR="perfect")
    line = the_line(result, "LGR_PERCEPTION_DETECTOR")
    assert line.startswith("lgr eval: ") and "'perfect'" in line and "semantic" in line
    assert not (out / "episodes.jsonl").exists() and not (out / "results.json").exists()


def test_eval_checks_every_in_process_service(tmp_path):
    result = lgr(["eval", "--house", str(HOUSE), "--episodes", "1", "--policies", "random", "--out", str(tmp_path)],
                 LGR_MAPPER_RESOLUTION_M="0")
    line = the_line(result, "LGR_MAPPER_RESOLUTION_M")
    assert "'0'" in line and "resolution_m must be > 0" in line


@pytest.mark.parametrize("args, variable, value, accepted", [
    (["perception"], "LGR_PERCEPTION_NOISE", "sloppy", "default, learned, perfect"),
    (["navigator"], "LGR_NAVIGATOR_FUSED_WEIGHT", "linear", "'exp' or 'inverse'"),
    (["simulator"], "LGR_SIM_RENDERER", "vulkan", "'auto', 'egl' or 'tiny'"),
    (["ranker", "worker"], "LGR_RANKER_BACKEND", "gpt", "'embedding', 'openai', 'gemini' or 'llm'"),
    (["status", "--wait", "30"], "LGR_ZENOH_MODE", "router", "'peer' or 'client'"),
    (["up"], "LGR_PERCEPTION_DETECTOR", "perfect", "semantic"),
    (["mapper"], "LGR_LOG_LEVEL", "loud", "DEBUG, ERROR, INFO, WARNING"),
])
def test_each_command_names_the_variable_its_value_and_what_is_accepted(args, variable, value, accepted):
    line = the_line(lgr(args, **{variable: value}), variable)
    shown = value.upper() if variable == "LGR_LOG_LEVEL" else value
    assert line.startswith(f"lgr {args[0]}") and f"{variable}='{shown}'" in line and accepted in line
