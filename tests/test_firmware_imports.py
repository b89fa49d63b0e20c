"""The firmware imports only ``protocol`` among our packages (and nothing of the emulator or plant)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

FIRMWARE = Path(__file__).resolve().parent.parent / "firmware"
OURS = {"protocol", "firmware", "emulator", "plant", "ground_station"}
ALLOWED = {"protocol", "firmware"}
EXEMPT = ("design", "avr")  # host-side tools, not firmware (docs/architecture.md)


def _sources() -> list[Path]:
    return [
        p for p in sorted(FIRMWARE.rglob("*.py")) if p.relative_to(FIRMWARE).parts[0] not in EXEMPT
    ]


def imported_packages(source: str) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            out |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module.split(".")[0])
    return out


TYPING_ONLY_ALLOWED = {"emulator.chip.mcu"}
"""What firmware may name for the type checker only: the chip's class, so that the
compiled build's register accesses are native calls (docs/architecture.md)."""


def _is_type_checking_block(node: ast.AST) -> bool:
    return (
        isinstance(node, ast.If)
        and isinstance(node.test, ast.Name)
        and node.test.id == "TYPE_CHECKING"
        and not node.orelse
    )


def runtime_and_typing_only_imports(source: str) -> tuple[set[str], set[str]]:
    """(top-level packages imported at run time, modules imported inside ``if TYPE_CHECKING:``)."""
    tree = ast.parse(source)
    typing_nodes: set[int] = set()
    typing_only: set[str] = set()
    for node in ast.walk(tree):
        if _is_type_checking_block(node):
            for inner in ast.walk(node):
                if isinstance(inner, ast.Import | ast.ImportFrom):
                    typing_nodes.add(id(inner))
                    if isinstance(inner, ast.Import):
                        typing_only |= {a.name for a in inner.names}
                    elif inner.module and inner.level == 0:
                        typing_only.add(inner.module)
    runtime: set[str] = set()
    for node in ast.walk(tree):
        if id(node) in typing_nodes:
            continue
        if isinstance(node, ast.Import):
            runtime |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            runtime.add(node.module.split(".")[0])
    return runtime, typing_only


def test_the_scanner_sees_both_import_forms():
    assert imported_packages("import plant.params\nfrom emulator.chip.mcu import Mcu\n") == {
        "plant",
        "emulator",
    }


def test_the_scanner_tells_typing_only_imports_from_run_time_ones():
    src = (
        "from typing import TYPE_CHECKING\n"
        "if TYPE_CHECKING:\n    from emulator.chip.mcu import Mcu\n"
        "import plant\n"
    )
    assert runtime_and_typing_only_imports(src) == ({"typing", "plant"}, {"emulator.chip.mcu"})
    src_else = "if TYPE_CHECKING:\n    pass\nelse:\n    from emulator.chip.mcu import Mcu\n"
    assert "emulator" in runtime_and_typing_only_imports(src_else)[0]


@pytest.mark.parametrize("path", _sources(), ids=lambda p: p.relative_to(FIRMWARE).as_posix())
def test_firmware_module_imports_only_protocol_among_our_packages(path: Path):
    runtime, typing_only = runtime_and_typing_only_imports(path.read_text())
    ours = runtime & OURS
    assert ours <= ALLOWED, f"{path.name} imports {sorted(ours - ALLOWED)}"
    foreign = {m for m in typing_only if m.split(".")[0] in OURS - ALLOWED}
    assert foreign <= TYPING_ONLY_ALLOWED, f"{path.name} names {sorted(foreign)} for typing"
