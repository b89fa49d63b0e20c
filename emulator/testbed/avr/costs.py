"""Measured AVR cycle costs of the law, the MK codec and every handler path, and their table.

``firmware/cycle_costs_measured.py`` is generated from a fixed vector set
(seeded random chains plus the edge vectors of :mod:`emulator.testbed.avr.equiv`)
run on simavr, so that the firmware's cost table (``firmware/costs.py``)
charges what the flashed C code costs instead of estimates. The law's cycle
count depends on the data but is deterministic, so the maximum and mean over
the fixed set are reproducible; ``tests/test_equiv_costs.py`` fails when the
table and a fresh measurement disagree.

The other laws (``OTHER_LAWS``: the thesis laws, ``firmware/law_constants_thesis*.py``
and their headers) are measured the same way, each on its own build (:func:`measure_law`).

Regenerate after changing the law or the codec::

    python3 -m emulator.testbed.avr.costs
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from emulator.testbed.avr import equiv, handler_costs
from emulator.testbed.avr.build import avr_source_dir, build_harness
from emulator.testbed.avr.runner import AvrHarness

#: the fixed vector set the table is measured on
COST_RANDOM_VECTORS = 2000
COST_SEED = 20_000_000

#: random gain sets (besides the designed and the 0/200 edge sets) law_set_gains is timed on
COST_GAIN_SETS = 64

#: payload of the DebugOut frame whose codec cost is measured, bytes (PROTOCOL.md)
DEBUG_OUT_PAYLOAD_BYTES = 66

TABLE_NAME = "cycle_costs_measured.py"


def table_path() -> Path:
    """``firmware/cycle_costs_measured.py`` of this tree."""
    return avr_source_dir().parent / TABLE_NAME


def set_gains_max(law: equiv.Law, harness: AvrHarness) -> int:
    """The worst ``law_set_gains`` over the designed, ``COST_GAIN_SETS`` seeded random and
    the two edge gain sets (each table checked against the Python's); the designed gains
    are installed again afterwards."""
    worst = 0
    try:
        for name, pcts in equiv.gain_sets(law.n_gains, COST_GAIN_SETS, equiv.GAIN_SEED):
            res = equiv.set_gain_set(law, harness, name, pcts, None)
            if not res.equal:
                raise equiv.HarnessError(f"gain set {name}: the AVR's gain table differs")
            worst = max(worst, res.cycles)
    finally:
        equiv.designed_gains(law, harness)
    return worst


def measure(law: equiv.Law, harness: AvrHarness) -> dict[str, int | tuple[int, ...]]:
    """Every table entry, measured now on ``harness`` (CPU cycles)."""
    equiv.designed_gains(law, harness)
    cases = equiv.random_cases(law, COST_RANDOM_VECTORS, seed=COST_SEED) + equiv.edge_cases(law)
    report = equiv.EquivReport()
    equiv.compare(law, harness, cases, report)
    if report.mismatches:
        raise equiv.HarnessError(
            f"{report.mismatches} mismatches: fix the equivalence before measuring costs"
        )
    payload = bytes(range(DEBUG_OUT_PAYLOAD_BYTES))
    from protocol.framing import encode_frame  # protocol is a leaf: always importable

    frame = encode_frame(1, "D", payload)
    _, enc_empty = harness.encode(1, "v", b"")
    _, enc_debug = harness.encode(1, "D", payload)
    _, enc_debug_crc = harness.encode(1, "D", payload, "crc16")
    harness.decoder_reset("mk", 512)
    dec = harness.decoder_feed(frame)
    if len(dec.frames) != 1:
        raise equiv.HarnessError("the AVR decoder did not accept the DebugOut frame")
    law_max = report.cycles_max
    out: dict[str, int | tuple[int, ...]] = {
        "LAW_STEP_CYCLES_MAX": law_max,
        "LAW_STEP_CYCLES_MEAN": round(report.cycles_mean),
        "COST_STEP5_ESTIMATE": 0,
        "COST_STEP6_LAW": law_max,
        "MK_ENCODE_EMPTY_CYCLES": enc_empty,
        "MK_ENCODE_DEBUG_OUT_CYCLES": enc_debug,
        "MK_ENCODE_DEBUG_OUT_CRC16_CYCLES": enc_debug_crc,
        "MK_DECODE_DEBUG_OUT_CYCLES": dec.cycles,
        "LAW_SET_GAINS_CYCLES_MAX": set_gains_max(law, harness),
    }
    out.update(handler_costs.measure(harness))
    return out


def law_prefix(law: str) -> str:
    """Table-name prefix of a law other than hexamac: ``thesis-printed`` -> ``THESIS_PRINTED``."""
    return law.upper().replace("-", "_")


def measure_law(law: equiv.Law, harness: AvrHarness, name: str) -> dict[str, int | tuple[int, ...]]:
    """The entries of law ``name`` (not hexamac, whose entries :func:`measure` gives),
    measured on ``harness`` (built with ``law=name``) over the same fixed vector set as the
    hexamac law's (CPU cycles)."""
    equiv.designed_gains(law, harness)
    cases = equiv.random_cases(law, COST_RANDOM_VECTORS, seed=COST_SEED) + equiv.edge_cases(law)
    report = equiv.EquivReport()
    equiv.compare(law, harness, cases, report)
    if report.mismatches:
        raise equiv.HarnessError(
            f"law {name}: {report.mismatches} mismatches: fix the equivalence before measuring"
        )
    p = law_prefix(name)
    return {
        f"{p}_LAW_STEP_CYCLES_MAX": report.cycles_max,
        f"{p}_LAW_STEP_CYCLES_MEAN": round(report.cycles_mean),
        f"COST_STEP6_LAW_{p}": report.cycles_max,
        f"{p}_LAW_SET_GAINS_CYCLES_MAX": set_gains_max(law, harness),
    }


OTHER_LAWS: tuple[str, ...] = ("thesis", "thesis-printed")
"""The laws besides hexamac (``firmware.law.laws.LAW_NAMES[1:]``) whose law step the table
holds."""


_DOCS: dict[str, str] = {
    "LAW_STEP_CYCLES_MAX": "Worst law_step (estimation + control, steps 5 and 6) over the fixed set.",
    "LAW_STEP_CYCLES_MEAN": "Mean law_step over the fixed set.",
    "COST_STEP5_ESTIMATE": (
        "Step 5 alone: 0, because law_step does estimation and control in one call, "
        "measured together and charged to step 6 (firmware/main.py adds the two)."
    ),
    "COST_STEP6_LAW": "Steps 5 and 6 together: LAW_STEP_CYCLES_MAX (the worst case is charged).",
    **{
        k: v
        for law in OTHER_LAWS
        for k, v in {
            f"{law_prefix(law)}_LAW_STEP_CYCLES_MAX": (
                f"Worst law_step of the {law} law (law.c with its header) over the fixed set."
            ),
            f"{law_prefix(law)}_LAW_STEP_CYCLES_MEAN": f"Mean law_step of the {law} law.",
            f"{law_prefix(law)}_LAW_SET_GAINS_CYCLES_MAX": (
                f"Worst law_set_gains of the {law} law over the fixed gain sets."
            ),
            f"COST_STEP6_LAW_{law_prefix(law)}": (
                f"Steps 5 and 6 together when the {law} law flies: "
                f"{law_prefix(law)}_LAW_STEP_CYCLES_MAX."
            ),
        }.items()
    },
    "MK_ENCODE_EMPTY_CYCLES": "mk_encode of a frame without payload (checksum mk).",
    "MK_ENCODE_DEBUG_OUT_CYCLES": "mk_encode of a 66-byte DebugOut frame (checksum mk).",
    "MK_ENCODE_DEBUG_OUT_CRC16_CYCLES": "mk_encode of a 66-byte DebugOut frame (checksum crc16).",
    "MK_DECODE_DEBUG_OUT_CYCLES": "mk_decoder_feed over every byte of one 66-byte DebugOut frame (mk).",
    "LAW_SET_GAINS_CYCLES_MAX": (
        f"Worst law_set_gains (the gain table from the settings' 27 percentages) over the "
        f"designed, {COST_GAIN_SETS} seeded random (seed {equiv.GAIN_SEED}) and two 0/200 "
        "edge gain sets."
    ),
    **handler_costs.DOCS,
}


def table_source(costs: dict[str, Any]) -> str:
    """Text of ``firmware/cycle_costs_measured.py``."""
    lines = [
        '"""AVR cycle costs measured on simavr (ATmega1284p, 20 MHz, avr-gcc -Os).',
        "",
        "GENERATED by ``python3 -m emulator.testbed.avr.costs`` from the flash-equivalence",
        f"run over a fixed vector set ({COST_RANDOM_VECTORS} seeded random steps, seed "
        f"{COST_SEED}, plus",
        "the edge vectors); do not edit. TIMER1 at clk/1 counts each call, overhead",
        "removed (docs/flash_equivalence.md). Handler paths and main-loop steps 2, 3, 4, 7:",
        "their C twins (firmware/avr/handlers.c), path by path, prologue to reti",
        "excluded (emulator/testbed/avr/handler_costs.py). ``tests/test_equiv_costs.py``",
        "fails when this table and a fresh measurement disagree. Read by",
        "``firmware/costs.py``.",
        '"""',
        "",
    ]
    for name, value in costs.items():
        if isinstance(value, tuple):
            lines.append(f"{name} = (")  # one item a line: ruff format's layout
            lines += [f"    {int(v)}," for v in value]
            lines.append(")")
        else:
            lines.append(f"{name} = {int(value)}")
        lines.append(f'"""{_DOCS.get(name, "CPU cycles.")} CPU cycles."""')
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python3 -m emulator.testbed.avr.costs", description=__doc__)
    ap.add_argument("--out", type=Path, default=None, help="file to write (default: the table)")
    ap.add_argument("--check", action="store_true", help="write nothing; exit 1 if stale")
    args = ap.parse_args(argv)
    import firmware.law as law_module  # a tool run by hand, like firmware.design
    from firmware.law.laws import LAW_NAMES, law_module_for

    law = equiv.Law(law_module)
    with AvrHarness(build_harness(with_law=True)) as h:
        table = measure(law, h)
    for name in OTHER_LAWS:
        with AvrHarness(build_harness(with_law=True, law=name)) as h:
            table.update(measure_law(equiv.Law(law_module_for(LAW_NAMES.index(name))), h, name))
    text = table_source(table)
    out = args.out or table_path()
    if args.check:
        current = out.read_text() if out.exists() else ""
        if current != text:
            print(f"{out} is stale: run python3 -m emulator.testbed.avr.costs", file=sys.stderr)
            return 1
        return 0
    out.write_text(text)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
