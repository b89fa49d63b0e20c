"""docs/flight.md's results table is generated from real runs and cannot drift from the code."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("flight_table", ROOT / "scripts" / "flight_table.py")
assert _spec is not None and _spec.loader is not None
ft = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(ft)


def test_a_row_says_crash_time_and_cause_settling_states_and_dashes_for_missing_holds():
    s = {
        "trial_seconds": 10.0, "max_tilt_deg": 52.02, "max_tilt_after_event_deg": 51.5,
        "max_position_error_m": None, "max_altitude_error_m": 0.794, "crashed": True,
        "crash": {"t_s": 19.88, "after_trial_s": 1.88, "cause": "the plant: flip"},
        "settling": {
            "roll": {"s": 0.0, "state": "never left the band", "band": 1.0, "unit": "deg"},
            "horizontal": {"s": 8.92, "state": "settled", "band": 0.1, "unit": "m"},
        },
    }  # fmt: skip
    got = ft.row("fail-prop1", s)
    assert got == (
        "| `fail-prop1` (6.7) | 10 s | 52.02 / 51.50 | - | 0.794 | roll: never left the band"
        " (1 deg), horizontal 8.92 s (0.1 m) | yes, 1.88 s after the trial start: the plant:"
        " flip |"
    )


def test_the_doc_has_exactly_one_generated_table_with_a_row_per_scenario():
    text = (ROOT / "docs" / "flight.md").read_text()
    assert text.count(ft.BEGIN) == 1 and text.count(ft.END) == 1
    block = ft.block_of(text)
    assert block is not None
    for name in ft.ROWS:
        assert sum(line.startswith(f"| `{name}`") for line in block.splitlines()) == 1


@pytest.mark.slow
def test_the_docs_table_is_what_the_code_flies_now(tmp_path):
    # Same scenario and seed -> same bytes on any machine, so the table depends only on
    # the code: a change that moves a result fails here until scripts/flight_table.py is
    # run again. Flies the 16 scenarios (about a minute with the compiled build).
    pytest.importorskip("emulator.testbed.flight.backend")
    fresh = ft.table(ft.summaries(0, tmp_path, refly=True), 0)
    doc = ft.block_of((ROOT / "docs" / "flight.md").read_text())
    assert doc == fresh, "docs/flight.md's table is stale: run scripts/flight_table.py"
