"""`lgr eval --houses-from DIR|GLOB`: a folder (or a glob) of house JSONs, ProcTHOR-10K's layout,
without one `--house` per file. The houses that fail `lgr house check` are skipped and listed
(stderr and `results.json`'s `meta.skipped_houses`), never fatal to the run: among 10,000
houses some have a room the robot cannot reach.
"""

from __future__ import annotations

import glob
import logging
from pathlib import Path

log = logging.getLogger(__name__)


def houses_from(spec: str) -> list[Path]:
    """The house files of a folder (its `*.json`, sorted) or of a glob (`**` recurses), sorted;
    raises FileNotFoundError when there are none."""
    folder = Path(spec)
    if folder.is_dir():
        files = sorted(p for p in folder.glob("*.json") if p.is_file())
    else:
        files = sorted(Path(p) for p in glob.glob(spec, recursive=True) if Path(p).is_file())
    if not files:
        raise FileNotFoundError(f"--houses-from {spec}: no house JSON there")
    return files


def house_problem(data: object, house_id: str, file: str | None = None) -> str | None:
    """Why `lgr house check` rejects a house (a JSON that does not parse as a house, a room the
    robot cannot reach), or None when it passes."""
    from lgr_common.errors import HouseError

    from lgr_simulator.cli import house_problems

    try:
        problems, _ = house_problems(data, house_id, file)
    except HouseError as exc:
        return exc.message
    return "; ".join(problems) or None


def file_problem(path: Path) -> str | None:
    """`house_problem` of a file (one that cannot be read or is not JSON fails too)."""
    from lgr_common.errors import HouseError

    from lgr_simulator.house import read_house_json

    try:
        data = read_house_json(path)
    except HouseError as exc:
        return exc.message
    return house_problem(data, path.stem, str(path))


def skip_failing(houses: list[Path], checked: set[Path]) -> tuple[list[Path], list[dict]]:
    """The houses to run (those of `checked` that fail the check left out, the others kept in
    order) and the skipped ones as `{"house": path, "problem": why}`, logged."""
    kept, skipped = [], []
    for path in houses:
        problem = file_problem(path) if path in checked else None
        if problem is None:
            kept.append(path)
        else:
            skipped.append({"house": str(path), "problem": problem})
            log.warning("skipping house %s: %s", path, problem)
    return kept, skipped
