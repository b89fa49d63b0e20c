"""The adaptive law's C twin on simavr computes the Python's bits, and what it costs.

CI runs 20,000 random vectors (chains of two mixer periods from random estimates),
the branch search (every gate, clamp, dead zone, saturation, abandonment, singular and
clipped solve, disarm, at every mixer stage), two scripted flights through time with
the state carried by the AVR, and every normalised divisor of the reciprocal. The
100,000-vector run is the slow test below (with ``HEXAMAC_ADAPTIVE_100K=1``) and
``python3 -m emulator.testbed.avr.adaptive_equiv`` (which prints the cycle table of
docs/control.md).
"""

from __future__ import annotations

import os
from collections.abc import Iterator

import pytest

from emulator.testbed.avr import adaptive_equiv as ae
from emulator.testbed.avr.build import build_harness
from emulator.testbed.avr.runner import AvrHarness
from emulator.testbed.avr.toolchain import ToolchainError
from firmware import cycle_costs_searched as searched
from firmware.law import adaptive as law_adaptive

pytestmark = pytest.mark.avr

LQG_WORST_CYCLES = searched.WORST_LAW_STEP_CYCLES["hexamac"]
"""The LQG law's worst case on simavr: the searched worst, not the fixed set's maximum
(firmware/cycle_costs_searched.py, docs/flash_equivalence.md "The worst case, searched")."""
FRAME_BUDGET_CYCLES = 39_062
"""25 % of the 156,250-cycle frame (QUALITY.md)."""


@pytest.fixture(scope="module")
def avr() -> Iterator[AvrHarness]:
    try:
        elf = build_harness(with_law=True)
    except ToolchainError as exc:
        pytest.fail(f"flash-equivalence toolchain unavailable: {exc}", pytrace=False)
    with AvrHarness(elf) as h:
        yield h


@pytest.fixture(scope="module")
def ci_report(avr) -> ae.Report:
    rep = ae.compare(avr, ae.random_cases(20_000, seed=1))
    ae.compare(avr, ae.branch_cases(), rep)
    ae.compare(avr, ae.scripted_cases(), rep)
    return rep


@pytest.fixture(scope="module")
def other_settings_report(avr) -> ae.Report:
    """Every named non-default settings set and two seeded ones, 1,000 random vectors
    each plus the branch search and the scripted flights, the table set on the AVR."""
    rep = ae.Report()
    for settings in {**ae.NAMED_SETS, **ae.seeded_sets(2, seed=7)}.values():
        ae.compare(avr, ae.cases_for(settings, 1_000, seed=3), rep)
    return rep


def test_non_default_adaptive_settings_match_bit_for_bit(other_settings_report):
    """gamma at both limits, eps 1 and 32767 RU, narrow and wide clamps, high thresholds:
    the AVR converts the settings into the same table and then computes the same bits."""
    rep = other_settings_report
    assert rep.tables == len(ae.NAMED_SETS) + 2
    assert rep.vectors > 8 * (1_000 + 2_000)
    assert rep.mismatches == [], "\n".join(rep.mismatches[:10])
    every = law_adaptive.AFLAG_ADAPTED | law_adaptive.AFLAG_CLAMP | law_adaptive.AFLAG_PUBLISHED
    assert rep.flags_seen & every == every


def test_a_non_default_table_is_charged_at_least_what_it_costs_on_simavr(other_settings_report):
    """``Ftc.extra_cycles`` charges a non-factory table ``ADAPTIVE_OTHER_TABLE_EXTRA_CYCLES``
    on top of the factory worst (its 3.41 takes the variable shifts)."""
    from firmware import costs as fw_costs

    charged = fw_costs.ADAPTIVE_UNIT_CYCLES + fw_costs.ADAPTIVE_OTHER_TABLE_EXTRA_CYCLES
    assert other_settings_report.worst <= charged, ae.format_report(other_settings_report)


def test_the_avr_adapts_with_the_table_it_was_sent(avr):
    """'p' is live: one 3.41 frame (slot 1, gate open, a rotor's deficit) on the AVR gives
    the Python's step for the table sent, and that step differs from the factory's."""
    st = ae.adaptive_reset()
    st.frame = 1
    st.he_k, st.he_uk, st.he_un = 2, -900, 150
    for i in range(6):
        setattr(st, f"ulag_{i + 1}", ae.W2_HOVER_Q4 >> 9)  # the rotors at hover speed (RU)
    inp = ae._hover()
    steps = {}
    gamma4 = (1024, 659, 0, 24576, 1638)
    for name, settings in (("factory", ae.FACTORY_SETTINGS), ("gamma 4/s", gamma4)):
        ae.set_table(avr, settings, ae.Report())
        raw = avr.call("A", inp.to_bytes() + st.to_bytes())
        out, new = ae.adaptive_step(inp, st, ae.adaptive_table(*settings))
        assert raw[:-4] == out.to_bytes() + new.to_bytes(), name
        assert out.flags & law_adaptive.AFLAG_ADAPTED
        steps[name] = new.lam_q16_3 - st.lam_q16_3
    assert steps["factory"] < 0
    assert abs(steps["gamma 4/s"] - 2 * steps["factory"]) <= 1  # gamma doubled, step doubled
    ae.set_table(avr, ae.FACTORY_SETTINGS, ae.Report())


def test_random_branch_and_scripted_vectors_match_bit_for_bit(ci_report):
    assert ci_report.vectors > 20_000
    assert ci_report.mismatches == [], "\n".join(ci_report.mismatches[:10])


def test_the_vectors_drive_every_flag_and_every_stage(ci_report):
    every = (
        law_adaptive.AFLAG_ADAPTED
        | law_adaptive.AFLAG_PUBLISHED
        | law_adaptive.AFLAG_SINGULAR
        | law_adaptive.AFLAG_CLIP
        | law_adaptive.AFLAG_CLAMP
    )
    assert ci_report.flags_seen & every == every
    assert sorted(ci_report.cycles_max) == [-1, *range(ae.STAGES)]


def test_reciprocal_matches_for_every_normalised_divisor(avr):
    bad, worst = ae.recip_check(avr, range(0x8000, 0x10000))
    assert bad == 0
    assert worst < 400


ADAPTIVE_CEILING_CYCLES = 8_500
"""Ratchet on the adaptive unit's worst frame over the CI vectors: measured 7,835 after
the issue-16 item-3 work (docs/control.md, "C twin and cost on simavr"), raised to 8,500
for signed commands (a reversible rotor, whose full-range random inputs now take the
signed lag) and the spin-up reaction's sum (branch ``reverse16``: 8,379 over
the 100,000 vectors); a change that makes the unit dearer again fails here before it
reaches the budget test below."""


def test_adaptive_worst_frame_stays_below_its_measured_ceiling(ci_report):
    assert ci_report.worst <= ADAPTIVE_CEILING_CYCLES, ae.format_report(ci_report)


@pytest.mark.xfail(
    strict=True,
    reason="cycle budget NOT met yet: the adaptive unit's worst frame is ~8,400 cycles "
    "on simavr against ~5,950 left by the LQG law's searched worst (docs/control.md, "
    "C twin and cost)",
)
def test_lqg_plus_adaptive_worst_frame_fits_a_quarter_of_the_frame(ci_report):
    assert LQG_WORST_CYCLES + ci_report.worst <= FRAME_BUDGET_CYCLES


@pytest.mark.slow
@pytest.mark.skipif(
    not os.environ.get("HEXAMAC_ADAPTIVE_100K"),
    reason="about 10 minutes: set HEXAMAC_ADAPTIVE_100K=1, or run "
    "python3 -m emulator.testbed.avr.adaptive_equiv",
)
def test_one_hundred_thousand_random_vectors_match(avr):
    rep = ae.compare(avr, ae.random_cases(100_000, seed=2))
    assert rep.mismatches == [], "\n".join(rep.mismatches[:10])
