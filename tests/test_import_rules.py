"""The import rules of docs/architecture.md hold for every module: one rule per folder.

A "room" is a top-level package, or for ``emulator`` one of its sub-packages
(``emulator.chip``, ``emulator.devices``, ``emulator.host``, ``emulator.testbed``);
every module of a folder may import only the rooms its folder's rule names, with no
file-level exceptions. The firmware's own rule (only ``protocol``, plus the chip's class
for the type checker) has its own test (tests/test_firmware_imports.py).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

OURS = ("protocol", "firmware", "emulator", "plant", "ground_station", "vision")

RULES: dict[str, frozenset[str]] = {
    # folder (relative to the repository): the rooms its modules may import
    "protocol": frozenset({"protocol"}),
    "plant": frozenset({"plant"}),
    "ground_station": frozenset({"ground_station", "protocol", "vision"}),
    # the vision computer's model, shared by fcgs vision and fcemu fly (docs/architecture.md)
    "vision": frozenset({"vision", "protocol"}),
    # the package's own files: `python -m emulator` is the testbed's `fcemu`
    "emulator": frozenset({"emulator.testbed"}),
    # the ATmega1284p: knows nothing outside itself
    "emulator/chip": frozenset({"emulator.chip"}),
    # the board and its bus devices: the chip they are wired to
    "emulator/devices": frozenset({"emulator.chip", "emulator.devices"}),
    # what a host attaches (bridges, VCD): the chip, the board, the wire format
    "emulator/host": frozenset({"protocol", "emulator.chip", "emulator.devices", "emulator.host"}),
    # the composition layer: the only room that knows the firmware and the plant
    "emulator/testbed": frozenset(
        {
            "protocol",
            "firmware",
            "plant",
            "emulator.chip",
            "emulator.devices",
            "emulator.host",
            "emulator.testbed",
            "vision",
        }
    ),
}


def _room(module: str) -> str | None:
    """The room of a dotted module name (None: not ours)."""
    parts = module.split(".")
    if parts[0] not in OURS:
        return None
    if parts[0] == "emulator" and len(parts) > 1:
        return "emulator." + parts[1]
    return parts[0]


def imported_rooms(source: str) -> set[str]:
    """Rooms of every absolute import in ``source`` (typing-only imports included)."""
    out: set[str] = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            # ``from emulator import chip`` names the sub-package
            names = (
                [f"{node.module}.{a.name}" for a in node.names]
                if node.module == "emulator"
                else [node.module]
            )
        else:
            continue
        out |= {r for n in names if (r := _room(n)) is not None}
    return out


def _folder_of(path: Path) -> str:
    """The most specific folder with a rule that holds ``path``."""
    rel = path.relative_to(ROOT).parent.as_posix()
    while rel not in RULES:
        if "/" not in rel:
            raise AssertionError(f"{path.relative_to(ROOT)} lies in no folder with a rule")
        rel = rel.rsplit("/", 1)[0]
    return rel


def _modules() -> list[Path]:
    tops = sorted({f.split("/")[0] for f in RULES})
    return [p for top in tops for p in sorted((ROOT / top).rglob("*.py"))]


@pytest.mark.parametrize("path", _modules(), ids=lambda p: p.relative_to(ROOT).as_posix())
def test_module_imports_only_what_its_folder_may(path: Path):
    folder = _folder_of(path)
    used = imported_rooms(path.read_text())
    assert used <= RULES[folder], (
        f"{path.relative_to(ROOT)} imports {sorted(used - RULES[folder])}; "
        f"{folder}/ may import {sorted(RULES[folder])}"
    )


def test_every_emulator_folder_has_its_own_rule():
    """A new sub-package of emulator/ must say what it may import (no silent inheritance)."""
    for d in sorted((ROOT / "emulator").iterdir()):
        if d.is_dir() and (d / "__init__.py").exists():
            assert d.relative_to(ROOT).as_posix() in RULES, f"{d.name}/ has no import rule"


def test_docs_state_the_same_rules():
    """docs/architecture.md's layout table names every folder with a rule."""
    text = (ROOT / "docs" / "architecture.md").read_text()
    for folder in RULES:
        assert f"`{folder}/`" in text, f"docs/architecture.md does not describe {folder}/"


def chip_import_graph() -> dict[str, set[str]]:
    """``{module: modules of emulator.chip it imports}`` for every module of emulator/chip,
    counting every import statement wherever it stands (``if TYPE_CHECKING:`` too: mypyc
    compiles those modules together, and a typing-only import is still a dependency)."""
    chip = ROOT / "emulator" / "chip"
    names = {p.stem for p in chip.glob("*.py") if p.stem != "__init__"}
    graph: dict[str, set[str]] = {}
    for name in sorted(names):
        deps: set[str] = set()
        for node in ast.walk(ast.parse((chip / f"{name}.py").read_text())):
            if isinstance(node, ast.Import):
                mods = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                # ``from emulator.chip import iom1284p`` names the module iom1284p
                mods = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            else:
                continue
            for mod in mods:
                parts = mod.split(".")
                if parts[:2] == ["emulator", "chip"] and len(parts) == 3 and parts[2] in names:
                    deps.add(parts[2])
        graph[name] = deps - {name}
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle of ``graph`` as ``[a, b, ..., a]``, or None."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(n: str) -> list[str] | None:
        state[n] = 1
        path.append(n)
        for d in sorted(graph.get(n, ())):
            if state.get(d) == 1:
                return path[path.index(d) :] + [d]
            if d not in state and (found := visit(d)) is not None:
                return found
        path.pop()
        state[n] = 2
        return None

    for n in sorted(graph):
        if n not in state and (found := visit(n)) is not None:
            return found
    return None


def test_find_cycle_finds_a_typing_only_cycle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set(), "c": {"a", "b"}}) is None


def test_no_import_cycle_among_the_chips_modules():
    """The chip is a core and peripherals on it, assembled by mcu.py: no module of
    emulator/chip imports, even for the type checker only, one that imports it back."""
    graph = chip_import_graph()
    assert {"core", "mcu", "timers", "adc"} <= set(graph)
    assert find_cycle(graph) is None, f"import cycle: {' -> '.join(find_cycle(graph) or [])}"
    # the core knows no peripheral; the peripherals know only the core and the bit names
    assert graph["core"] <= {"iom1284p"}
    for name, deps in graph.items():
        if name not in ("mcu", "core", "iom1284p"):
            assert deps <= {"core", "iom1284p"}, f"{name} imports {sorted(deps)}"
