"""The FlightCtrl glue's C twin on simavr computes the Python's bits, and what it costs.

``firmware/law/ftc.py`` (what ``firmware/ftc.py`` runs in the emulated firmware) against
``firmware/avr/ftc.c``: 3,000 random frames over the full C ranges, the edge set (the R/C
switch at 499/500/501, channel none 255, every flags byte under every gate, each gate
alone, extreme ring sums and rate differences, the commands at their limits), 300
mixer copies, and two synthetic flights through glue, unit and copy with the states
carried on the AVR. Needs avr-gcc and simavr; without them the tests FAIL (not skip),
as every flash-equivalence test here (docs/flash_equivalence.md). A flown scenario is
replayed by ``python3 -m emulator.testbed.avr.ftc_equiv --flight NAME`` and by the slow
test below (``HEXAMAC_FTC_FLIGHT=1``).
"""

from __future__ import annotations

import os
from collections.abc import Iterator

import pytest

from emulator.testbed.avr import ftc_equiv as fe
from emulator.testbed.avr.build import build_harness
from emulator.testbed.avr.runner import AvrHarness
from emulator.testbed.avr.toolchain import ToolchainError
from firmware import costs as fw_costs
from firmware.law import ftc as glue

pytestmark = pytest.mark.avr


def _elf(**kw):
    try:
        return build_harness(with_law=True, **kw)
    except ToolchainError as exc:
        pytest.fail(f"flash-equivalence toolchain unavailable: {exc}", pytrace=False)


@pytest.fixture(scope="module")
def avr() -> Iterator[AvrHarness]:
    with AvrHarness(_elf()) as h:
        yield h


@pytest.fixture(scope="module")
def ci_report(avr) -> fe.Report:
    return fe.run_all(avr, 3_000, seed=1, n_publish=300)


def test_random_edge_publish_and_scripted_vectors_match_bit_for_bit(ci_report):
    v = ci_report.vectors
    assert v["frame"] > 7_000 and v["frame reversible"] > 200
    assert v["publish"] + v["publish reversible"] == 1 + 300 + 48
    assert v["publish reversible"] > 20
    # four scripted flights: serial on, off, on with non-default adaptive settings, and
    # one with a reversible rotor
    assert v["pipeline"] == 2_048
    assert ci_report.mismatches == [], ci_report.first_detail


def test_the_vectors_set_and_clear_every_status_bit(ci_report):
    bits = (
        glue.STATE_ENABLED,
        glue.STATE_SERIAL_ON,
        glue.STATE_RC_ON,
        glue.STATE_ARMED,
        glue.STATE_IN_AIR,
        glue.STATE_SATURATED,
    )
    for bit in bits:
        assert any(s & bit for s in ci_report.status_seen), bit
        assert any(not s & bit for s in ci_report.status_seen), bit


def test_the_edge_set_puts_the_switch_at_its_threshold():
    """499 and 500 are off, 501 on, on a live channel with the signal good; 255 is always on."""
    on = {}
    for c in fe.edge_frame_cases():
        i = c.inp
        if not c.source.startswith("switch") or i.rc_ok != 1:
            continue
        if i.stick in (499, 500, 501) and c.st.serial_on == 1:
            _, st = glue.ftc_frame(i, c.st)
            on.setdefault((i.ch_adaptive, i.stick), set()).add(st.rc_on)
    assert on[(0, 499)] == on[(0, 500)] == {0} and on[(0, 501)] == {1}
    assert on[(glue.CH_NONE, 499)] == {1}


def test_the_firmware_charges_at_least_what_the_glue_costs_on_simavr(ci_report):
    """``firmware.costs.FTC_GLUE_CYCLES`` (measured 852 + 271 over 104,870 frames) covers the
    CI vectors' worst; a change that makes the glue dearer fails here until it is re-measured."""
    charged = fw_costs.FTC_GLUE_CYCLES
    worst = ci_report.worst["frame"] + ci_report.worst["publish"]
    assert worst <= charged, fe.format_report(ci_report)
    assert ci_report.worst["pipeline glue (frame + publish)"] <= charged


def test_a_reversible_build_is_charged_what_its_signed_rotor_costs_on_simavr(ci_report):
    """NOT THE HARDWARE: ``FTC_GLUE_REVERSIBLE_CYCLES`` (2,741 + 358) covers the frames that mix
    the reversible rotor signed and the scripted flight with one."""
    charged = fw_costs.FTC_GLUE_REVERSIBLE_CYCLES
    w = ci_report.worst
    assert w["frame reversible"] + w["publish reversible"] <= charged, fe.format_report(ci_report)
    assert w["pipeline glue (frame + publish) reversible"] <= charged
    assert w["frame reversible"] > w["frame"]  # the signed path did run


def test_an_altered_gyro_scale_in_the_c_glue_is_caught():
    """The comparison can fail: the glue built with GYRO_TO_RATE_Q12 one LSB off differs."""
    from firmware import law_constants as LC

    elf = _elf(constant_overrides={"GYRO_TO_RATE_Q12": LC.GYRO_TO_RATE_Q12 + 1})
    with AvrHarness(elf) as h:
        rep = fe.compare_frames(h, fe.edge_frame_cases(), fe.Report())
    assert rep.mismatches and "pdot_q8" in rep.first_detail


@pytest.mark.slow
@pytest.mark.skipif(
    not os.environ.get("HEXAMAC_FTC_FLIGHT"),
    reason="about a minute: set HEXAMAC_FTC_FLIGHT=1, or run "
    "python3 -m emulator.testbed.avr.ftc_equiv --flight fail-prop1-adaptive",
)
def test_a_flown_adaptive_trial_replays_bit_for_bit(avr):
    run = fe.flight_run("fail-prop1-adaptive", 2.0)
    rep = fe.compare_pipeline(avr, run, fe.Report())
    assert rep.vectors["pipeline"] > 500
    assert rep.mismatches == [], rep.first_detail
    # the same trial with non-default adaptive settings in the EEPROM (gamma 4/s, eps,
    # clamps, threshold): the AVR gets the settings ('p') and replays the flight
    odd = {"ada_gamma_q8": 1024, "ada_eps_ru": 400, "ada_lambda_max_q14": 28000,
           "ada_abandon_q14": 2500}  # fmt: skip
    run = fe.flight_run("fail-prop1-adaptive", 2.0, settings=odd)
    assert run.settings == (1024, 400, 0, 28000, 2500)
    rep = fe.compare_pipeline(avr, run, fe.Report())
    assert rep.vectors["pipeline"] > 500
    assert rep.mismatches == [], rep.first_detail
