"""Layers: no component imports the front door, nothing imports the tests, and nothing imports a
component by its folder's name.

world/, robot/, comms/, shared/ and analysis/ are the components, installed as swarmevo.world,
swarmevo.robot, ... (pyproject.toml); the rest of swarmevo (config, CLI, runners, API) is the
front door over them, which bench/ measures and so may import. tests/ is no package of an
installed swarmevo: nothing outside it imports it. A component imported by its folder's name
(`from comms import ...`) would work in a checkout only, and would collide, installed, with
other distributions' packages (Robot Framework's `robot`). Imports are read from the source
(ast), so an import inside a function counts as one at the top, and so does
importlib.import_module("...")."""

import ast
from pathlib import Path

from swarmevo import COMPONENT_FOLDERS

ROOT = Path(__file__).resolve().parents[1]


def imported(source: str) -> set[str]:
    """The modules a module's source imports, by their full names (relative imports stay in
    their package and are not counted)."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module)
        elif (isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant)
              and isinstance(node.args[0].value, str)
              and (isinstance(node.func, ast.Attribute) and node.func.attr == "import_module"
                   or isinstance(node.func, ast.Name) and node.func.id in ("import_module",
                                                                           "__import__"))):
            names.add(node.args[0].value)
    return names


def kind(name: str) -> str | None:
    """'front door', 'tests' or 'folder name' for an import that some folder may not make."""
    top, _, rest = name.partition(".")
    if top == "swarmevo" and rest.split(".")[0] not in COMPONENT_FOLDERS:
        return "front door"
    if top == "tests":
        return "tests"
    if top in COMPONENT_FOLDERS:
        return "folder name"
    return None


BANNED: dict[str, frozenset[str]] = {
    **{folder: frozenset({"front door", "tests", "folder name"}) for folder in COMPONENT_FOLDERS},
    "swarmevo": frozenset({"tests", "folder name"}),
    "bench": frozenset({"tests", "folder name"}),
    "tests": frozenset({"folder name"}),
}
"""What each folder's modules may not import."""


def violations(root: Path) -> list[str]:
    """'path imports name (kind)' for every module under `root`'s folders that imports what its
    folder may not."""
    return [f"{path.relative_to(root)} imports {name} ({kind(name)})"
            for folder, banned in BANNED.items()
            for path in sorted((root / folder).rglob("*.py"))
            for name in sorted(imported(path.read_text(encoding="utf-8")))
            if kind(name) in banned]


def test_no_component_imports_the_front_door_or_a_folder_name_and_nothing_imports_the_tests():
    assert violations(ROOT) == []


def test_every_folder_of_python_code_is_checked():
    folders = {p.parent.name for p in ROOT.glob("*/*.py") if not p.parent.name.startswith(".")}
    assert folders <= set(BANNED), folders - set(BANNED)


def test_the_check_sees_each_kind_of_import(tmp_path):
    modules = {  # imports main had before they were fixed, and ones allowed
        "analysis/offline/drift.py": "def sample():\n    from swarmevo.config import Config\n",
        "bench/viewer_idle.py": "from tests.browser_check import CHECK_RUN, free_port  # noqa\n",
        "comms/runfile.py": "def load():\n    from swarmevo.config import config_from_dict\n",
        "world/a.py": "import swarmevo.simulation as s\nimport tests\nimport swarmevo.world.core\n",
        "robot/b.py": "import importlib\nm = importlib.import_module('swarmevo.cli')\n",
        "swarmevo/c.py": "from tests import helpers\nfrom comms import runfile\nfrom . import api\n",
        "bench/d.py": "import swarmevo\nfrom swarmevo.simulation import Simulation\n",
        "analysis/e.py": "from swarmevo.shared.config import Config\nfrom robot import selection\n",
        "tests/f.py": "from swarmevo.comms import session\nimport world.core\n",
    }
    for name, source in modules.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(source)
    assert violations(tmp_path) == [
        "world/a.py imports swarmevo.simulation (front door)", "world/a.py imports tests (tests)",
        "robot/b.py imports swarmevo.cli (front door)",
        "comms/runfile.py imports swarmevo.config (front door)",
        "analysis/e.py imports robot (folder name)",
        "analysis/offline/drift.py imports swarmevo.config (front door)",
        "swarmevo/c.py imports comms (folder name)", "swarmevo/c.py imports tests (tests)",
        "bench/viewer_idle.py imports tests.browser_check (tests)",
        "tests/f.py imports world.core (folder name)"]
