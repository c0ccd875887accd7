"""`python tests/eval/evaluator_image.py ARGS…` runs `lgr ARGS…` as the evaluator image would
(the navigator's image: lgr-common, lgr-cli, lgr-navigator and lgr-eval, with what they
require): importing a module of any other installed distribution (the simulator, perception,
mapper and ranker packages, torch, pybullet, httpx, …) fails here as it would there.

`install()` puts the same guard in the running process."""

from __future__ import annotations

import importlib.abc
import re
import sys
from importlib.metadata import PackageNotFoundError, distribution, packages_distributions

IMAGE = ("lgr-common", "lgr-cli", "lgr-navigator", "lgr-eval")
BASE = frozenset({"pip", "setuptools", "wheel"})
"""What python:3.11-slim carries besides the standard library."""


def requirements(*packages: str) -> set[str]:
    """The distributions `pip install PACKAGES` pulls in, transitively (extras left out)."""
    todo, seen = list(packages), set()
    while todo:
        name = todo.pop().lower().replace("_", "-")
        if name in seen:
            continue
        seen.add(name)
        try:
            requires = distribution(name).requires or []
        except PackageNotFoundError:
            continue
        todo += [re.split(r"[ ;<>=!~\[(]", r, maxsplit=1)[0] for r in requires if "extra ==" not in r]
    return seen


def outside_the_image() -> frozenset[str]:
    """Top-level modules of this environment that the image has not."""
    inside = requirements(*IMAGE) | BASE
    return frozenset(module for module, dists in packages_distributions().items()
                     if not {d.lower().replace("_", "-") for d in dists} & inside)


class OutsideTheImage(importlib.abc.MetaPathFinder):
    def __init__(self, blocked: frozenset[str]) -> None:
        self.blocked = blocked

    def find_spec(self, name, path=None, target=None):
        if name.partition(".")[0] in self.blocked:
            raise ModuleNotFoundError(f"No module named {name!r} (not in the evaluator image)", name=name)
        return None


def install() -> frozenset[str]:
    """Guard this process's imports; returns the modules it refuses."""
    blocked = outside_the_image()
    assert {"lgr_simulator", "lgr_perception", "lgr_mapper", "lgr_ranker"} <= blocked, blocked
    loaded = sorted(m for m in sys.modules if m.partition(".")[0] in blocked)
    assert not loaded, f"already imported: {loaded}"
    sys.meta_path.insert(0, OutsideTheImage(blocked))
    return blocked


if __name__ == "__main__":
    install()
    from lgr_cli.main import main

    main(sys.argv[1:])
