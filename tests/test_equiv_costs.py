"""The measured cycle-cost table equals a fresh measurement on simavr.

``firmware/cycle_costs_measured.py`` is what the firmware's cost table charges
for the law step and the codec; it must be what the current C code costs on
the fixed vector set (regenerate with ``python3 -m emulator.testbed.avr.costs``).
"""

from __future__ import annotations

import importlib

import pytest

import firmware.law as law_module
from emulator.testbed.avr import costs, equiv
from emulator.testbed.avr.build import build_harness
from emulator.testbed.avr.runner import AvrHarness
from emulator.testbed.avr.toolchain import ToolchainError

pytestmark = pytest.mark.avr


def test_cycle_cost_table_equals_a_fresh_measurement():
    try:
        elf = build_harness(with_law=True)
    except ToolchainError as exc:
        pytest.fail(f"flash-equivalence toolchain unavailable: {exc}", pytrace=False)
    with AvrHarness(elf) as h:
        fresh = costs.measure(equiv.Law(law_module), h)
    table = importlib.import_module("firmware.cycle_costs_measured")
    recorded = {name: getattr(table, name, None) for name in fresh}
    assert recorded == fresh, "stale table: run python3 -m emulator.testbed.avr.costs"


@pytest.mark.parametrize("name", costs.OTHER_LAWS)
def test_each_other_laws_cost_entries_equal_a_fresh_measurement_on_its_own_build(name):
    from firmware.law.laws import LAW_NAMES, law_module_for

    try:
        elf = build_harness(with_law=True, law=name)
    except ToolchainError as exc:
        pytest.fail(f"flash-equivalence toolchain unavailable: {exc}", pytrace=False)
    with AvrHarness(elf) as h:
        fresh = costs.measure_law(equiv.Law(law_module_for(LAW_NAMES.index(name))), h, name)
    table = importlib.import_module("firmware.cycle_costs_measured")
    recorded = {k: getattr(table, k, None) for k in fresh}
    assert recorded == fresh, "stale table: run python3 -m emulator.testbed.avr.costs"
    # the firmware charges it while that law flies
    from firmware import costs as fw_costs

    charged = fw_costs.LAW_STEP_COSTS[LAW_NAMES.index(name)]
    assert fresh[f"{costs.law_prefix(name)}_LAW_STEP_CYCLES_MAX"] == charged


def test_the_firmware_charges_the_hexamac_law_step_while_hexamac_flies():
    from firmware import costs as fw_costs
    from firmware.law.laws import LAW_HEXAMAC, LAW_NAMES

    assert len(fw_costs.LAW_STEP_COSTS) == len(LAW_NAMES)
    assert fw_costs.LAW_STEP_COSTS[LAW_HEXAMAC] == fw_costs.COST_STEP6_LAW


def test_firmware_cost_table_charges_the_measured_law_step():
    from firmware import costs as fw_costs
    from firmware import cycle_costs_measured as measured

    assert fw_costs.COST_STEP5_ESTIMATE + fw_costs.COST_STEP6_LAW == measured.LAW_STEP_CYCLES_MAX


def test_every_cost_the_firmware_charges_is_measured_or_a_named_estimate():
    from firmware import costs as fw_costs
    from firmware import cycle_costs_measured as measured

    measured_values = {v for k, v in vars(measured).items() if k.isupper()}
    unexplained = []
    for name, value in vars(fw_costs).items():
        if not name.startswith("COST_") or name in fw_costs.ESTIMATED_COSTS:
            continue
        derived = name in (
            "COST_STEP1_PER_BYTE",
            "COST_STEP8_FRAME_BASE",
            "COST_STEP8_PER_PAYLOAD_BYTE",
        )
        if not derived and value not in measured_values:
            unexplained.append(name)
    assert unexplained == []
    # every handler path measured is charged by the firmware's entry of the same name (the
    # worse of two variants where the firmware does not tell them apart: beeps, round kinds)
    for name, value in vars(measured).items():
        if name.startswith("COST_ISR_") and not name.endswith(
            ("_BEEP", "_BEEP_OVERRUN", "_PARAMS", "_PARAM_READ")
        ):
            charged = getattr(fw_costs, name)
            assert charged == value or (isinstance(value, int) and charged >= value), name


def test_estimated_costs_are_named_in_the_firmware_docs():
    from pathlib import Path

    from firmware import costs as fw_costs

    doc = (Path(__file__).resolve().parents[1] / "docs" / "firmware.md").read_text()
    assert [n for n in fw_costs.ESTIMATED_COSTS if n not in doc] == []


def _add_instructions(avr_gcc: str, tmp_path, value: int) -> list[str]:
    """The instructions avr-gcc emits, with the firmware's flags, for the handlers'
    ``isr_cycles += value`` on a volatile uint32_t."""
    import subprocess

    from emulator.testbed.avr.build import AVR_CFLAGS

    src = tmp_path / "add.c"
    src.write_text(
        "#include <stdint.h>\nvolatile uint32_t isr_cycles;\n"
        f"void f(void) {{ isr_cycles += (uint32_t){value}; }}\n"
    )
    flags = [f for f in AVR_CFLAGS if not f.startswith("-W")]
    asm = subprocess.run(
        [avr_gcc, *flags, "-S", "-o", "-", str(src)], capture_output=True, text=True, check=True
    ).stdout
    body = asm.split("f:", 1)[1].split(".size", 1)[0]
    words = [ln.split() for ln in body.splitlines() if ln.startswith("\t")]
    return [w[0] for w in words if w and not w[0].startswith(".")]


ADD_CYCLES = {"lds": 2, "sts": 2, "subi": 1, "sbci": 1, "add": 1, "adc": 1, "ldi": 1,
              "mov": 1, "movw": 1, "adiw": 2, "sbiw": 2, "clr": 1}  # fmt: skip
"""ATmega1284p cycles of the instructions avr-gcc uses for a 32-bit add of a constant
(datasheet instruction set summary; ``ret`` is left out, the handlers inline the add)."""


def _cycles(instructions: list[str]) -> int:
    body = [i for i in instructions if i != "ret"]
    unknown = sorted({i for i in body if i not in ADD_CYCLES})
    assert not unknown, f"no cycle count for {unknown}"
    return sum(ADD_CYCLES[i] for i in body)


def test_the_handlers_placeholder_cost_add_takes_the_cycles_of_every_charged_cost(tmp_path):
    # handlers.c measures each path with `isr_cycles += HX_COST` (100); the firmware adds
    # the measured cost itself. avr-gcc picks the add's instructions by the constant's
    # bytes (adiw + adc for one below 64, one subi fewer for a zero low byte such as
    # 256), so the measurement holds only if every cost the handlers charge takes the
    # placeholder's cycles.
    from emulator.testbed.avr.toolchain import find_toolchain
    from firmware import cycle_costs_measured as measured

    try:
        tc = find_toolchain()
    except ToolchainError as exc:
        pytest.skip(str(exc))
    placeholder = _cycles(_add_instructions(tc.avr_gcc, tmp_path, 100))
    assert placeholder == 4 * 2 + 4 * 1 + 4 * 2  # four lds, subi + three sbci, four sts
    assert _cycles(_add_instructions(tc.avr_gcc, tmp_path, 256)) != placeholder  # can fail
    charged = sorted(
        {v for k, v in vars(measured).items() if k.startswith("COST_ISR_") and isinstance(v, int)}
    )
    assert charged
    differ = {
        v: c
        for v in charged
        if (c := _cycles(_add_instructions(tc.avr_gcc, tmp_path, v))) != placeholder
    }
    assert differ == {}, f"placeholder {placeholder} cycles"
