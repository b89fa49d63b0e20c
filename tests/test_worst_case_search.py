"""The worst-case search of the law step's AVR cycles (emulator/testbed/avr/worst_case.py).

A three-generation search with the stored search's seed and children runs the same first
three generations as the stored one (each generation's draws depend only on the seed,
the generation and the niches so far), so it can never find more than the stored worst
unless the law or its build changed: then this fails and the stored figures are stale.
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest

import firmware.law as law_module
from emulator.testbed.avr import costs, equiv
from emulator.testbed.avr import worst_case as wc
from emulator.testbed.avr.build import build_harness
from emulator.testbed.avr.runner import AvrHarness
from emulator.testbed.avr.toolchain import ToolchainError
from firmware import cycle_costs_measured as measured
from firmware import cycle_costs_searched as searched

pytestmark = pytest.mark.avr

GENERATIONS = 3


@pytest.fixture(scope="module")
def run() -> Iterator[tuple[equiv.Law, AvrHarness, wc.SearchResult]]:
    try:
        elf = build_harness(with_law=True)
    except ToolchainError as exc:
        pytest.fail(f"flash-equivalence toolchain unavailable: {exc}", pytrace=False)
    law = equiv.Law(law_module)
    cases = equiv.random_cases(law, costs.COST_RANDOM_VECTORS, seed=costs.COST_SEED)
    cases += equiv.edge_cases(law)
    with AvrHarness(elf) as h:
        res = wc.search(
            law, h, "hexamac", GENERATIONS, searched.SEARCH_CHILDREN, searched.SEARCH_SEED, cases
        )
        yield law, h, res


def test_the_search_starts_from_the_cost_tables_own_maximum(run):
    _, _, res = run
    assert res.sample_max == measured.LAW_STEP_CYCLES_MAX
    assert res.sample_max == searched.SAMPLE_MAX_LAW_STEP_CYCLES["hexamac"]


def test_a_short_search_finds_no_more_than_the_stored_worst_case(run):
    _, _, res = run
    assert res.worst.cycles <= searched.WORST_LAW_STEP_CYCLES["hexamac"], (
        "the law got dearer: run python3 -m emulator.testbed.avr.worst_case --update"
    )


def test_every_step_the_search_ran_matches_the_python_law(run):
    _, _, res = run
    assert res.mismatches == 0
    assert res.evaluated > 3000


def test_the_worst_vector_replays_from_reset_to_the_same_cycles_alone(run):
    law, h, res = run
    mixer, chain = res.chain_of(res.worst)
    state, inputs = wc.replay_chain(law, mixer, chain)
    assert state.to_bytes() == res.pool[res.worst.pool_index].state.to_bytes()
    raw = h.call("L", inputs.to_bytes() + state.to_bytes())
    n = law.Outputs.SIZE + law.State.SIZE
    assert int.from_bytes(raw[n : n + 4], "little") == res.worst.cycles
    out, new = law.step(inputs, state)
    assert raw[:n] == out.to_bytes() + new.to_bytes()


def test_the_niches_cover_every_mode_and_every_saturation_flag(run):
    from firmware.law.step import FLAG_ERR_SAT, FLAG_IDLE, FLAG_RANGE, FLAG_TOP

    law, _, res = run
    modes = {k[0] for k in res.niches}
    assert modes == {0, 1, 2, 3, 4}
    flags = 0
    for k in res.niches:
        flags |= k[1]
    assert flags == FLAG_RANGE | FLAG_TOP | FLAG_IDLE | FLAG_ERR_SAT
    assert {k[2] for k in res.niches} >= set(range(1, law.n_mixers + 1))


def test_the_stored_search_started_from_the_current_cost_table_for_every_law():
    """After the cost table is regenerated with other maxima, the stored search is stale."""
    assert searched.SAMPLE_MAX_LAW_STEP_CYCLES["hexamac"] == measured.LAW_STEP_CYCLES_MAX
    assert searched.SAMPLE_MAX_LAW_STEP_CYCLES["thesis"] == measured.THESIS_LAW_STEP_CYCLES_MAX
    assert (
        searched.SAMPLE_MAX_LAW_STEP_CYCLES["thesis-printed"]
        == measured.THESIS_PRINTED_LAW_STEP_CYCLES_MAX
    )
