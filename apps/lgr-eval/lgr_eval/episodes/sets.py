"""The fixed house sets of the evaluation protocol (issues 13 and 32, services/navigator/README.md):

- `tuning`: every default is chosen on these, and only these;
- `report`: every figure in the READMEs comes from these; nothing is tuned on them;
- `tuning-branching`, `report-branching` (issue 32): the same two roles on the branching homes
  of `data/houses/branching/` (6-8 rooms round a hub, two bedrooms and two bathrooms or more:
  houses where choosing a door is a room-level decision), generated from disjoint seeds and
  committed as files (`data/houses/branching/regenerate.sh`).

Real houses are files of `data/houses/`; generated ones are made from their seed by the
simulator's generator (deterministic), written once into a cache folder and reused.
The lists were fixed before any tuning of this protocol began and must not change after a
report has been run on them (a house moved from `report` to `tuning` is no longer held out).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[4]
HOUSES_DIR = REPO / "data" / "houses"


@dataclass(frozen=True)
class HouseSet:
    name: str
    real: tuple[str, ...]
    """House ids (file stems) in data/houses/."""
    generated: tuple[int, ...] = ()
    """Generator seeds; the house id is `generated_s{seed}`."""
    committed: tuple[str, ...] = ()
    """Committed generated houses: paths under data/houses/ without `.json` (the id is the stem)."""

    def ids(self) -> set[str]:
        return {*self.real, *(generated_id(g) for g in self.generated), *(Path(c).name for c in self.committed)}


SETS: dict[str, HouseSet] = {
    # The four real houses tuned on before (the two example houses) or looked at while fixing
    # the open-plan walls (zg0, zg1), and the generated houses the previous defaults were
    # tuned on (seeds 11-13).
    "tuning": HouseSet("tuning", real=("procthor_4room_mq1", "procthor_kitchen_living_mq8",
                                       "procthor_4room_zg0", "procthor_4room_zg1"),
                       generated=(11, 12, 13)),
    # Every other real house, and generator seeds no one has used.
    "report": HouseSet("report", real=("procthor_4room_zg2", "procthor_4room_zg3", "procthor_4room_zg4",
                                       "procthor_4room_zg5", "procthor_4room_zg6", "procthor_4room_zg7"),
                       generated=(21, 22)),
    # The branching homes (issue 32), seeds 1000-1007 and 2000-2009 of `lgr house generate
    # --layout branching` (committed: the default layout's generator must not change them).
    "tuning-branching": HouseSet("tuning-branching", real=(),
                                 committed=tuple(f"branching/tuning/branching_s{s}" for s in range(1000, 1008))),
    "report-branching": HouseSet("report-branching", real=(),
                                 committed=tuple(f"branching/report/branching_s{s}" for s in range(2000, 2010))),
}
TUNING_SETS = ("tuning", "tuning-branching")
"""The sets anything may be fitted on (defaults, the room-ceiling bound's room statistics)."""


def generated_id(seed: int) -> str:
    return f"generated_s{seed}"


def generated_house(seed: int, cache: Path) -> Path:
    """The generated house of a seed, written into `cache` the first time."""
    path = cache / f"{generated_id(seed)}.json"
    if not path.is_file():
        from lgr_simulator.generator import generate_house

        cache.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".json.tmp")
        tmp.write_text(generate_house(seed))
        tmp.replace(path)
    return path


def house_files(name: str, cache: Path, houses_dir: Path = HOUSES_DIR) -> list[Path]:
    """The house files of a set: real ones first, then the committed ones, then the generated
    ones; raises KeyError for an unknown set and FileNotFoundError for a file that is missing."""
    chosen = SETS[name]
    files = []
    for house_id in (*chosen.real, *chosen.committed):
        path = houses_dir / f"{house_id}.json"
        if not path.is_file():
            raise FileNotFoundError(f"house {house_id} of set {name!r} is missing: {path}")
        files.append(path)
    return files + [generated_house(seed, cache) for seed in chosen.generated]


def overlap() -> set[str]:
    """House ids in two sets or more (none, by construction; a test keeps it so): every pair
    is checked, not only what all sets share."""
    seen: dict[str, str] = {}
    shared: set[str] = set()
    for house_set in SETS.values():
        for house_id in house_set.ids():
            if seen.setdefault(house_id, house_set.name) != house_set.name:
                shared.add(house_id)
    return shared
