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
            ("_BEEP", "_BEEP_OVERRUN", "_PARAMS")
        ):
            charged = getattr(fw_costs, name)
            assert charged == value or (isinstance(value, int) and charged >= value), name


def test_estimated_costs_are_named_in_the_firmware_docs():
    from pathlib import Path

    from firmware import costs as fw_costs

    doc = (Path(__file__).resolve().parents[1] / "docs" / "firmware.md").read_text()
    assert [n for n in fw_costs.ESTIMATED_COSTS if n not in doc] == []
