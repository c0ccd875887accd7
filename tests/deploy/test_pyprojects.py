"""Our pyprojects install without setuptools deprecation warnings (issue 12): `project.license`
is an SPDX string, read by a setuptools that knows it."""

from __future__ import annotations

import os
import tomllib
import warnings
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
PYPROJECTS = sorted([*REPO.glob("libs/*/pyproject.toml"), *REPO.glob("services/*/pyproject.toml"),
                     *REPO.glob("apps/*/pyproject.toml")])


@pytest.mark.parametrize("path", PYPROJECTS, ids=lambda p: p.parent.name)
def test_license_is_an_spdx_string_and_setuptools_reads_it_without_warnings(path, monkeypatch):
    from setuptools.config.pyprojecttoml import apply_configuration
    from setuptools.dist import Distribution

    project = tomllib.loads(path.read_text())
    assert isinstance(project["project"]["license"], str)
    assert "setuptools>=77" in project["build-system"]["requires"]  # the first to read SPDX strings
    monkeypatch.chdir(path.parent)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        apply_configuration(Distribution(), "pyproject.toml")
    assert [str(w.message).splitlines()[0] for w in caught] == []
