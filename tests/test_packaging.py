"""The package as pyproject.toml builds it: every package of the repository's component folders
is in the wheel, under swarmevo (the wheel itself is built, installed beside Robot Framework and
run by .ci/wheel-check)."""

import tomllib
from pathlib import Path

from swarmevo import COMPONENT_FOLDERS

ROOT = Path(__file__).resolve().parents[1]


def test_every_package_of_the_folders_is_built_under_swarmevo():
    setuptools = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    mapping = setuptools["package-dir"]
    assert mapping == {"swarmevo": "swarmevo",
                       **{f"swarmevo.{f}": f for f in COMPONENT_FOLDERS}}
    folders = {"swarmevo": "swarmevo", **{f: f"swarmevo.{f}" for f in COMPONENT_FOLDERS}}
    found = set()
    for folder, package in folders.items():
        for init in (ROOT / folder).rglob("__init__.py"):
            inner = init.parent.relative_to(ROOT / folder).parts
            found.add(".".join((package, *inner)))
    assert sorted(setuptools["packages"]) == sorted(found)
