"""`lgr eval --executor ray` on a real Ray cluster on loopback (`ray start --head` plus one worker
node, one CPU each): 2 houses × 3 episodes × 2 policies, given with `--houses-from` beside a house
that fails `lgr house check`. While it runs, the worker running one episode is killed once
(SIGKILL, mid-episode: Ray retries the task) and every worker that runs another one is killed
(Ray gives up after `--ray-retries 1`: that episode alone is recorded with the error). The
results.json equals the one of `--executor local` on the same arguments, the given-up episode
aside; the house that fails the check is skipped and listed by both."""

from __future__ import annotations

import json
import os
import secrets
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

ray = pytest.importorskip("ray", reason="Ray is not installed: pip install 'lgr-eval[ray]' (make venv installs it)")

from lgr_eval.commands.eval import main as eval_main  # noqa: E402
from lgr_eval.results.report import sort_records, write_results  # noqa: E402
from lgr_eval.episodes.tasks import EpisodeRecord  # noqa: E402

from tests.conftest import HOUSES, free_port  # noqa: E402
from tests.simulator.houses import two_rooms  # noqa: E402

pytestmark = pytest.mark.slow
FAST = {"LGR_SIM_RENDERER": "tiny", "LGR_SIM_MESHES": "false", "LGR_SIM_WIDTH": "64", "LGR_SIM_HEIGHT": "48",
        "LGR_SIM_VIEWS": "4", "LGR_RANKER_BACKEND": "openai", "LGR_RANKER_API_KEY": "none",
        "LGR_RANKER_RETRIES": "0", "RAY_USAGE_STATS_ENABLED": "0"}
"""Small tiny-renderer views and a ranker that is not there (every viewpoint neutral, the
documented fallback), so a worker starts without a language model: the executor is tested."""


@pytest.fixture(scope="module")
def env() -> dict[str, str]:
    # The cluster and the evaluator share a token (Ray's token authentication: the default since
    # Ray 2.61, asked for explicitly so that every Ray the pin admits runs the same way).
    values = {**FAST, "LGR_RANKER_BASE_URL": f"http://127.0.0.1:{free_port()}",
              "RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN": secrets.token_hex(32)}
    saved = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    yield dict(os.environ)
    for key, value in saved.items():
        if value is None:
            os.environ.pop(key, None)
        else:
            os.environ[key] = value


class Node:
    """`ray start --block` in a process group of its own (stopped with the group, by its id)."""

    def __init__(self, args: list[str], env: dict[str, str]) -> None:
        ray_cli = Path(sys.executable).with_name("ray")
        self.process = subprocess.Popen([str(ray_cli), "start", "--block", "--num-cpus", "1",
                                         "--object-store-memory", str(100 * 1024 * 1024),
                                         "--disable-usage-stats", *args], env=env, stdout=subprocess.PIPE,
                                        stderr=subprocess.STDOUT, text=True, start_new_session=True)
        self.lines: list[str] = []
        self.started = threading.Event()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.process.stdout:
            self.lines.append(line)
            if "Ray runtime started" in line:
                self.started.set()

    def wait(self, timeout_s: float = 120.0) -> None:
        deadline = time.monotonic() + timeout_s
        while not self.started.wait(0.5):
            assert self.process.poll() is None and time.monotonic() < deadline, "".join(self.lines[-30:])

    def stop(self) -> None:
        """SIGKILL to the node's process group: `ray start`, its raylet (and GCS) and their workers."""
        try:
            os.killpg(self.process.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        self.process.wait(30)


class Cluster:
    """A head and a worker node on loopback, started in the background: `address()` waits."""

    def __init__(self, env: dict[str, str]) -> None:
        self.env, self.port = env, free_port()
        self.nodes = [Node(["--head", "--node-ip-address", "127.0.0.1", "--port", str(self.port),
                            "--include-dashboard=false"], env)]
        self.joining = threading.Thread(target=self._join, daemon=True)
        self.joining.start()

    def _join(self) -> None:
        if self.nodes[0].started.wait(120):
            self.nodes.append(Node(["--address", f"127.0.0.1:{self.port}", "--node-ip-address", "127.0.0.1"],
                                   self.env))

    def address(self) -> str:
        self.nodes[0].wait()
        self.joining.join()
        self.nodes[1].wait()
        return f"127.0.0.1:{self.port}"

    def stop(self) -> None:
        self.joining.join()
        for node in reversed(self.nodes):
            node.stop()


@pytest.fixture(scope="module")
def cluster(env):
    cluster = Cluster(env)
    try:
        yield cluster
    finally:
        cluster.stop()


@pytest.fixture(scope="module")
def houses(tmp_path_factory) -> Path:
    """ProcTHOR-10K's layout: a folder of house JSONs, one of which fails `lgr house check`."""
    folder = tmp_path_factory.mktemp("houses")
    for name in ("procthor_4room_mq1", "procthor_kitchen_living_mq8"):
        shutil.copy(HOUSES / f"{name}.json", folder / f"{name}.json")
    (folder / "closed.json").write_text(json.dumps(two_rooms(door=False)))  # a room without a door
    return folder


def arguments(houses: Path, out: Path) -> list[str]:
    return ["--houses-from", str(houses), "--episodes", "3", "--policies", "nearest,random", "--seed", "5",
            "--max-viewpoints", "4", "--pictures", "0", "--out", str(out)]


def ray_tasks() -> dict[int, str]:
    """pid -> process title of this machine's Ray workers running a task (`ray::NAME`)."""
    out = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                title = (entry / "cmdline").read_bytes().split(b"\0", 1)[0].decode(errors="replace")
            except OSError:
                continue
            if title.startswith("ray::lgr-episode "):
                out[int(entry.name)] = title.removeprefix("ray::lgr-episode ")
    return out


class Killer(threading.Thread):
    """SIGKILL, while they run it, to the worker of the task titled `once` (the first time only) and
    to every worker of a task that starts with episode `always` (alone or as a batch's first)."""

    def __init__(self, once: str, always: str) -> None:
        super().__init__(daemon=True)
        self.once, self.always = once, always
        self.killed: dict[int, str] = {}
        self.done = threading.Event()

    def run(self) -> None:
        while not self.done.wait(0.05):
            for pid, episode in ray_tasks().items():
                if pid in self.killed:
                    continue
                poisoned = episode == self.always or episode.startswith(f"{self.always} +")
                if poisoned or (episode == self.once and self.once not in self.killed.values()):
                    try:
                        os.kill(pid, signal.SIGKILL)
                    except ProcessLookupError:
                        continue
                    self.killed[pid] = episode


def comparable(results: dict) -> dict:
    episodes = [{k: v for k, v in e.items() if k != "wall_s"} for e in results["episodes"]]
    meta = {k: results["meta"].get(k) for k in ("houses", "policies", "episodes_per_house", "seed", "skipped_houses")}
    return {**results, "episodes": episodes, "meta": meta}


def test_ray_run_with_killed_workers_gives_the_local_results(cluster, houses, tmp_path, env, capsys) -> None:
    local_out, ray_out = tmp_path / "local", tmp_path / "ray"
    assert eval_main(arguments(houses, local_out)) == 0
    assert "skipped 1 houses" in capsys.readouterr().err
    local = json.loads((local_out / "results.json").read_text())
    assert len(local["episodes"]) == 12 and not any(e["error"] for e in local["episodes"])
    assert [h["house"] for h in local["meta"]["skipped_houses"]] == [str(houses / "closed.json")]
    assert "not reachable" in local["meta"]["skipped_houses"][0]["problem"]

    # Batches of 2: one episode of one house, both policies (nearest first). The batch of
    # order[2] dies once (Ray runs it again); the batch of order[6] keeps dying, is split, and
    # then order[6] alone keeps dying (given up) while order[7] completes on its own.
    order = [f"{e['episode']}-{e['policy']}" for e in local["episodes"]]
    killer = Killer(once=f"{order[2]} +1", always=order[6])
    killer.start()
    try:
        run = subprocess.run([sys.executable, "-m", "lgr_cli", "eval", *arguments(houses, ray_out),
                              "--executor", "ray", "--ray-address", cluster.address(), "--ray-retries", "1",
                              "--ray-batch", "2"],
                             env=env, capture_output=True, text=True, timeout=240)
    finally:
        killer.done.set()
        killer.join()
    assert run.returncode == 0, run.stderr[-3000:]
    assert "lgr eval: 100%" in run.stderr and "skipped 1 houses" in run.stderr
    assert sorted(killer.killed.values()) == sorted([f"{order[2]} +1", *[f"{order[6]} +1"] * 2, *[order[6]] * 2])

    results = json.loads((ray_out / "results.json").read_text())
    assert results["meta"]["ray"] | {"address": None} == {
        "address": None, "nodes": 2, "cpus": 2.0, "houses_shipped": 3, "batch": 2, "batches_split": 1,
        "episodes_given_up": 1, "episodes_timed_out": 0}
    given_up = [e for e in results["episodes"] if e["error"]]
    assert [f"{e['episode']}-{e['policy']}" for e in given_up] == [order[6]]
    assert given_up[0]["stop_reason"] == "error" and "Ray gave up" in given_up[0]["error"]
    journal = [json.loads(line) for line in (ray_out / "episodes.jsonl").read_text().splitlines()]
    assert len(journal) == 12  # written by the driver as the results came

    # The local results with that one episode given up the same way: equal in every other respect.
    expected_records = [EpisodeRecord(**e) for e in local["episodes"]]
    expected_records[6] = EpisodeRecord(**given_up[0])
    expected = write_results(tmp_path / "expected", sort_records(expected_records, ["nearest", "random"]),
                             local["meta"])
    assert comparable(results) == comparable(json.loads(json.dumps(expected)))


def test_a_task_without_a_result_is_cancelled_and_recorded(cluster, env) -> None:
    """A task the cluster never runs (it asks for a resource no node has) does not hang the run:
    after the timeout it is cancelled and recorded as that episode's error."""
    from lgr_common.messages import EpisodesQuery, HouseRef

    from lgr_eval.executors import ray_cluster
    from lgr_eval.episodes.tasks import EpisodeTask
    from lgr_simulator.simulator import Simulator

    simulator = Simulator("sampler")
    house = HouseRef(house_id="mq1", path=str(HOUSES / "procthor_4room_mq1.json"))
    spec = simulator.episodes(EpisodesQuery(house=house, count=1, seed=0)).episodes[0]
    simulator.close()
    task = EpisodeTask(spec, house, "random", 0)
    report = ray_cluster.connect(cluster.address(), 1)
    try:
        def submit(batch):
            return ray_cluster._episodes.options(resources={"no-such-node": 1}).remote(batch, [ray.put({})])

        records = list(ray_cluster.run_tasks([[task, task]], submit, report, task_timeout_s=1.0, poll_s=0.2))
    finally:
        ray.shutdown()
    assert [r.stop_reason for r in records] == ["error", "error"] and "within 1 s" in records[0].error
    assert (report.batches_split, report.episodes_timed_out, report.nodes) == (1, 2, 2)


def test_batches_hold_episodes_of_one_house_in_task_order() -> None:
    from lgr_common.messages import EpisodeSpec, HouseRef, RobotPose

    from lgr_eval.executors.ray_cluster import batch_size, batches
    from lgr_eval.episodes.tasks import EpisodeTask

    def task(house: str, index: int, policy: str) -> EpisodeTask:
        spec = EpisodeSpec(house_id=house, index=index, episode_id=f"{house}-e{index}", start=RobotPose(x=1, z=1),
                           target="bed", target_type="Bed", shortest_path_m=4.0)
        return EpisodeTask(spec, HouseRef(house_id=house, path=f"/{house}.json"), policy, 0)

    tasks = [task(h, i, p) for i in range(3) for h in ("a", "b") for p in ("nearest", "random")]
    names = [[t.episode_id for t in b] for b in batches(tasks, 4)]
    assert names == [["a-e0-nearest", "a-e0-random", "a-e1-nearest", "a-e1-random"],
                     ["b-e0-nearest", "b-e0-random", "b-e1-nearest", "b-e1-random"],
                     ["a-e2-nearest", "a-e2-random"], ["b-e2-nearest", "b-e2-random"]]
    assert [len(b) for b in batches(tasks, 1)] == [1] * 12
    many = [task(f"h{n}", i, p) for i in range(3) for n in range(100) for p in ("nearest", "random")]
    assert batch_size(tasks, 2) == 1 and batch_size(tasks, 1) == 3  # 4 tasks per CPU at least
    assert batch_size(many, 8) == 6 and batch_size(many, 64) == 2  # at most a whole house


def test_an_address_where_no_cluster_listens_is_refused_at_once() -> None:
    """Ray itself would wait for the missing cluster without end."""
    from lgr_common.errors import LgrError

    from lgr_eval.executors import ray_cluster

    port = free_port()
    with pytest.raises(LgrError, match=f"no Ray cluster at 127.0.0.1:{port}: Connection refused"):
        ray_cluster.connect(f"127.0.0.1:{port}", 1)
    assert not ray.is_initialized()
