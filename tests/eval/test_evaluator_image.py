"""The evaluator image (the navigator's: Dockerfile with SERVICE=navigator APP=apps/lgr-eval)
installs lgr-common, lgr-cli, the navigator and lgr-eval only: `lgr eval --mode services` must run with nothing else importable
(evaluator_image.py guards the imports). The whole services-mode run under that guard is
test_eval_modes.py; these are the fast checks."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

from lgr_cli.stack import private_env

from tests.conftest import HOUSES

REPO = Path(__file__).resolve().parents[2]
IMAGE = Path(__file__).with_name("evaluator_image.py")
HOUSE = HOUSES / "procthor_4room_mq1.json"


def in_image(code: str) -> subprocess.CompletedProcess:
    script = "import tests.eval.evaluator_image as image\nimage.install()\n" + textwrap.dedent(code)
    return subprocess.run([sys.executable, "-c", script], cwd=REPO, env=private_env(), capture_output=True,
                          text=True, timeout=120)


def test_the_services_mode_path_imports_no_other_service_package(tmp_path):
    run = in_image(f"""
        import asyncio, sys
        from pathlib import Path
        from lgr_eval.backends.recording import EvalRecording
        from lgr_eval.commands.eval import executor, parse_args, plan
        from lgr_eval.episodes.plan import house_ref, make_tasks
        from lgr_eval.results import pictures, report  # noqa: F401
        args = parse_args(["--house", {str(HOUSE)!r}, "--episodes", "1", "--policies", "lgr-fused,random",
                           "--mode", "services", "--jobs", "2", "--out", {str(tmp_path)!r}])
        make_tasks(plan(args), {{}})
        recording = EvalRecording(None, Path({str(tmp_path / "run.mcap")!r}))

        async def build():
            chosen = executor(plan(args), "services", recording)
            assert len(chosen.robots) == 2 and chosen.retry, chosen
            await chosen.aclose()

        asyncio.run(build())
        recording.close()
        # No simulator package: the pictures are drawn without the target's footprints.
        assert pictures.target_footprints(house_ref(Path({str(HOUSE)!r}), True), "Toilet") == []
        print("services-mode path imported")
    """)
    assert run.returncode == 0, run.stderr[-3000:]
    assert "services-mode path imported" in run.stdout


def test_the_guard_refuses_what_the_image_has_not():
    run = in_image("import lgr_simulator\n")
    assert run.returncode == 1 and "not in the evaluator image" in run.stderr


def test_the_command_and_its_refusals_in_the_image(tmp_path):
    helps = subprocess.run([sys.executable, str(IMAGE), "eval", "--help"], cwd=REPO, capture_output=True, text=True,
                           timeout=120)
    assert helps.returncode == 0 and "--mode" in helps.stdout, helps.stderr[-3000:]
    for extra, message in ((["--policies", "random+perfect"], "lgr-perception"),
                           (["--houses-from", str(HOUSES)], "pip install lgr-simulator")):
        run = subprocess.run([sys.executable, str(IMAGE), "eval", "--mode", "services", "--house", str(HOUSE),
                              "--out", str(tmp_path), *extra], cwd=REPO, capture_output=True, text=True, timeout=120)
        assert run.returncode == 2 and message in run.stderr, run.stderr[-3000:]
        assert "Traceback" not in run.stderr
