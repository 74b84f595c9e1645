"""Layers: no component imports the front door, and nothing imports the tests.

world/, robot/, comms/ and analysis/ are the components; swarmevo/ is the front door over them
(config, CLI, runners, API), which bench/ measures and so may import. tests/ is no package of an
installed swarmevo: nothing outside it imports it. Imports are read from the source (ast), so an
import inside a function counts as one at the top, and so does importlib.import_module("...")."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
COMPONENTS = ("world", "robot", "comms", "analysis")
BANNED: dict[str, frozenset[str]] = {
    **{folder: frozenset({"swarmevo", "tests"}) for folder in COMPONENTS},
    "swarmevo": frozenset({"tests"}),
    "bench": frozenset({"tests"}),
}
"""The top-level packages each folder's modules may not import."""


def imported(source: str) -> set[str]:
    """The top-level names a module's source imports (relative imports stay in their package
    and are not counted)."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
        elif (isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant)
              and isinstance(node.args[0].value, str)
              and (isinstance(node.func, ast.Attribute) and node.func.attr == "import_module"
                   or isinstance(node.func, ast.Name) and node.func.id in ("import_module",
                                                                           "__import__"))):
            names.add(node.args[0].value.split(".")[0])
    return names


def violations(root: Path) -> list[str]:
    """'path imports name' for every module under `root`'s folders that imports what its folder
    may not."""
    return [f"{path.relative_to(root)} imports {name}"
            for folder, banned in BANNED.items()
            for path in sorted((root / folder).rglob("*.py"))
            for name in sorted(imported(path.read_text(encoding="utf-8")) & banned)]


def test_no_component_imports_the_front_door_and_nothing_imports_the_tests():
    assert violations(ROOT) == []


def test_every_folder_of_python_code_is_checked():
    folders = {p.parent.name for p in ROOT.glob("*/*.py") if not p.parent.name.startswith(".")}
    assert folders - {"tests"} <= set(BANNED), folders - {"tests"} - set(BANNED)


def test_the_check_sees_each_kind_of_import(tmp_path):
    modules = {  # the imports main had before they were fixed, and ones allowed
        "analysis/offline/drift.py": "def sample():\n    from swarmevo.config import Config\n",
        "bench/viewer_idle.py": "from tests.browser_check import CHECK_RUN, free_port  # noqa\n",
        "comms/runfile.py": "def load():\n    from swarmevo.config import config_from_dict\n",
        "world/a.py": "import swarmevo.simulation as s\nimport tests\n",
        "robot/b.py": "import importlib\nm = importlib.import_module('swarmevo.cli')\n",
        "swarmevo/c.py": "from tests import helpers\nfrom comms import runfile\nfrom . import api\n",
        "bench/d.py": "import swarmevo\nfrom swarmevo.simulation import Simulation\n",
        "analysis/e.py": "from comms.runfile import Config\nfrom robot import selection\n",
    }
    for name, source in modules.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(source)
    assert violations(tmp_path) == [
        "world/a.py imports swarmevo", "world/a.py imports tests", "robot/b.py imports swarmevo",
        "comms/runfile.py imports swarmevo", "analysis/offline/drift.py imports swarmevo",
        "swarmevo/c.py imports tests", "bench/viewer_idle.py imports tests"]
