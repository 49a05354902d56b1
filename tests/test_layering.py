"""The package's layering, ``models`` <- ``planning``, ``perception`` <- ``systems`` <-
``scenarios`` (each may import only what stands below it), and imports at module top only."""

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

# Layer -> the shelfpick subpackages it may import (besides itself and the top-level utilities in
# the ``shelfpick`` package, such as ``shelfpick.progress``).
ALLOWED = {
    "models": set(),
    "planning": {"models"},
    "perception": {"models"},
    "systems": {"models", "planning", "perception"},
    "scenarios": {"models", "planning", "perception", "systems"},
}
# Function-local imports are allowed only for optional heavy dependencies a user may lack.
OPTIONAL_MODULES = {"octomap", "open3d", "ray"}


def _imported_modules(tree: ast.AST) -> list[tuple[int, str]]:
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.extend((node.lineno, alias.name) for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.append((node.lineno, node.module))
    return found


def layer_violations(root: Path) -> list[str]:
    """Every import in ``root``'s layer folders of a shelfpick layer above the importer's."""
    violations = []
    for layer, allowed in ALLOWED.items():
        for path in sorted((root / layer).rglob("*.py")):
            for line, module in _imported_modules(ast.parse(path.read_text())):
                parts = module.split(".")
                if parts[0] != "shelfpick" or len(parts) < 2 or parts[1] not in ALLOWED:
                    continue
                if parts[1] != layer and parts[1] not in allowed:
                    violations.append(
                        f"{path.relative_to(root)}:{line}: {layer} imports {module}"
                    )
    return violations


def local_import_violations(root: Path, folders) -> list[str]:
    """Every import statement inside a function body, except of an optional dependency."""
    violations = []
    for folder in folders:
        for path in sorted((root / folder).rglob("*.py")):
            tree = ast.parse(path.read_text())
            for function in ast.walk(tree):
                if not isinstance(function, ast.FunctionDef | ast.AsyncFunctionDef):
                    continue
                for line, module in _imported_modules(function):
                    if module.split(".")[0] not in OPTIONAL_MODULES:
                        violations.append(
                            f"{path.relative_to(root)}:{line}: {function.name} imports {module}"
                        )
    return violations


def test_each_layer_imports_only_the_layers_below_it():
    assert layer_violations(REPO) == []


def test_a_lower_layer_importing_a_higher_one_is_reported(tmp_path):
    for layer in ALLOWED:
        (tmp_path / layer).mkdir()
    (tmp_path / "perception" / "bad.py").write_text(
        "import numpy\nfrom shelfpick.systems.station import Station\n"
    )
    (tmp_path / "systems" / "bad.py").write_text(
        "def f():\n    import shelfpick.scenarios.schema\n"
    )
    (tmp_path / "scenarios" / "fine.py").write_text("from shelfpick.systems import station\n")
    assert layer_violations(tmp_path) == [
        "perception/bad.py:2: perception imports shelfpick.systems.station",
        "systems/bad.py:2: systems imports shelfpick.scenarios.schema",
    ]


def test_imports_stand_at_module_top():
    folders = ("models", "perception", "planning", "systems", "scenarios", "bench", "shelfpick",
               "tests")
    assert local_import_violations(REPO, folders) == []


def test_a_function_local_import_is_reported(tmp_path):
    (tmp_path / "systems").mkdir()
    (tmp_path / "systems" / "lazy.py").write_text(
        "def f():\n    import open3d\n    from shelfpick.models import catalog\n"
    )
    assert local_import_violations(tmp_path, ["systems"]) == [
        "systems/lazy.py:3: f imports shelfpick.models"
    ]
