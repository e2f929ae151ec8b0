"""The layers are a contract (pyproject.toml, `lint-imports` in `make test`): it holds on the tree, it breaks on an
import that runs back up, and no module reaches into another's private names."""

from __future__ import annotations

import ast
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# lint-imports on a copy of the tree: the editable install's finder would send `import app` back to this checkout.
LINT = """
import sys
sys.meta_path[:] = [f for f in sys.meta_path if not type(f).__module__.startswith("_editable_")]
sys.path.insert(0, sys.argv[1])
from importlinter.cli import lint_imports
sys.exit(lint_imports(config_filename=sys.argv[1] + "/pyproject.toml", no_cache=True))
"""


def _lint_copy(tmp_path: Path, plant: tuple[str, str] | None = None) -> subprocess.CompletedProcess:
    shutil.copytree(ROOT / "app", tmp_path / "app", ignore=shutil.ignore_patterns("*.so", "__pycache__", "*.cpp",
                                                                                "*.hpp"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    if plant is not None:
        module, line = plant
        path = tmp_path / module
        path.write_text(path.read_text(encoding="utf-8") + f"\n{line}\n", encoding="utf-8")
    return subprocess.run([sys.executable, "-c", LINT, str(tmp_path)], capture_output=True, text=True, timeout=300,
                          cwd=tmp_path)


def test_the_layer_contract_holds_on_the_tree(tmp_path):
    done = _lint_copy(tmp_path)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    assert "1 kept, 0 broken" in done.stdout


@pytest.mark.parametrize("module, line", [
    ("app/model/frames.py", "from app.ui import labels  # a model importing the UI"),
    ("app/control/types.py", "import app.rig  # the controller importing what runs it"),
    ("app/runner/compare.py", "from app.server import commands  # two packages of one layer"),
])
def test_an_import_back_up_a_layer_breaks_the_contract(tmp_path, module, line):
    done = _lint_copy(tmp_path, (module, line))
    assert done.returncode != 0 and "BROKEN" in done.stdout, done.stdout[-2000:] + done.stderr[-2000:]
    importer = module.removesuffix(".py").replace("/", ".")
    assert importer in done.stdout, done.stdout[-2000:]


def _private_imports(path: Path) -> list[str]:
    """`from app.x import _name` where app.x is another module: a private name used from outside. A package's
    private submodule (its compiled core, `from app.control import _core`) may be imported within the package."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    here = ".".join(path.relative_to(ROOT).with_suffix("").parts)
    package = here.rpartition(".")[0] if path.name != "__init__.py" else here.removesuffix(".__init__")
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("app"):
            for alias in node.names:
                private = alias.name.startswith("_") and not alias.name.startswith("__")
                own_submodule = node.module == package
                if private and node.module != here and not own_submodule:
                    out.append(f"{here}: from {node.module} import {alias.name}")
    return out


def test_no_module_imports_another_modules_private_name():
    found = [hit for path in sorted((ROOT / "app").rglob("*.py")) for hit in _private_imports(path)]
    assert not found, found
