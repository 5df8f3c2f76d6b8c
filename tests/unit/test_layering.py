"""Dependencies point one way: the pure core does no I/O and reads no clock, and the product
package does not depend on the simulator.

Every import statement counts, at module level or inside a function: an import placed in a
function to dodge a cycle is still a dependency.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = ROOT / "flightsw"

CORE_MAY_IMPORT = frozenset(
    {
        # the standard library's pure parts
        "__future__", "abc", "bisect", "collections", "dataclasses", "enum", "functools",
        "heapq", "itertools", "math", "numbers", "operator", "statistics", "typing",
        # numerics and message types
        "filterpy", "msgspec", "numpy", "pyrvo", "scipy",
    }
)  # fmt: skip
"""Top-level modules ``flightsw/core`` may import besides itself. Anything else (files,
sockets, processes, threads, clocks, logging, the bus, the autopilot) belongs to a shell;
time reaches the core as data. A new pure dependency is added here on purpose."""

CLI_TABLE = PACKAGE / "cli.py"
"""The one module of ``flightsw`` that names ``sitl``: its command table (by module path)."""


def imported_modules(path: Path) -> set[str]:
    """Every module ``path`` imports, as dotted names (relative imports resolved)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = ".".join(path.relative_to(ROOT).with_suffix("").parts[:-1])
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                names.add(".".join([*base, node.module] if node.module else base))
            else:
                names.add(node.module or "")
    return names


def core_violations(files: list[Path]) -> list[str]:
    bad = []
    for path in files:
        for name in sorted(imported_modules(path)):
            top = name.split(".")[0]
            if name.startswith("flightsw.core") or top in CORE_MAY_IMPORT:
                continue
            bad.append(f"{path.relative_to(ROOT)} imports {name}")
    return bad


def simulator_violations(files: list[Path]) -> list[str]:
    return [
        f"{path.relative_to(ROOT)} imports {name}"
        for path in files
        if path != CLI_TABLE
        for name in sorted(imported_modules(path))
        if name.split(".")[0] == "sitl"
    ]


def test_the_core_imports_no_io_and_no_clock():
    files = sorted((PACKAGE / "core").rglob("*.py"))
    assert len(files) > 10
    assert core_violations(files) == []


def test_nothing_in_flightsw_but_the_command_table_depends_on_the_simulator():
    assert simulator_violations(sorted(PACKAGE.rglob("*.py"))) == []


def test_the_command_table_reaches_the_simulator_commands_only_through_sitl_commands():
    from flightsw.cli import COMMANDS

    simulator = [module for _name, module, _help in COMMANDS if module.startswith("sitl")]
    assert simulator and all(m.startswith("sitl.commands.") for m in simulator)


@pytest.mark.parametrize(
    ("where", "source", "module", "check"),
    [
        ("core/planted.py", "import time\n", "time", core_violations),
        ("core/planted.py", "def f():\n    from pathlib import Path\n", "pathlib", core_violations),
        ("core/planted.py", "from ..peer_bus import GroundStation\n", "flightsw.peer_bus",
         core_violations),
        ("planted.py", "def f():\n    from sitl.fastsim import run_fast\n", "sitl.fastsim",
         simulator_violations),
    ],
)  # fmt: skip
def test_a_forbidden_import_is_found(tmp_path, monkeypatch, where, source, module, check):
    """The checks above can fail: each planted import, at module level or in a function,
    absolute or relative, is reported."""
    monkeypatch.setattr(f"{__name__}.ROOT", tmp_path)
    path = tmp_path / "flightsw" / where
    path.parent.mkdir(parents=True)
    path.write_text(source)
    assert check([path]) == [f"flightsw/{where} imports {module}"]
