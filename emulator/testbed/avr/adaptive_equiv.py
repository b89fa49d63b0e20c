"""Flash-equivalence of the adaptive law: ``adaptive_step`` in Python and on simavr.

The same vectors go through ``firmware.law.adaptive.adaptive_step`` and through its C
twin ``firmware/avr/adaptive.c`` in the AVR harness (requests 'A' / 'B'); every output
and every state field after every step must be equal, and the AVR's cycle count of
each step is recorded per mixer stage (the ``frame`` the step starts in).

Vector sources:

* :func:`random_cases`: chains of ``CHAIN`` steps (two whole mixer periods) from the
  reset state with random estimates (uniform on ``[0, LAMBDA_MAX]``, sometimes one or
  more below the abandonment threshold, sometimes all below it: singular solves), the
  inputs drawn over their C types' full range or near a hover, the gate bits random;
* :func:`branch_cases`: a search that drives every branch: each gate alone, the
  clamps, the dead zone of 3.10 (``r <= eps``), ``r = 0``, saturated quotients, an
  abandoned rotor, a singular solve, clipped mixer entries, disarm, each stage;
* :func:`scripted_cases`: flights through time on a noise-free model plant (a step of
  one rotor's effectiveness to 0.5, a total loss), where the AVR carries its own state.

Every case names the adaptive settings it runs with (gamma, eps, clamps, abandonment:
``Case.settings``, the five ``ada_*`` fields of ``protocol.messages.Settings``). Before
the first case of other settings the harness gets them with request 'p' and converts
them itself (``adaptive_set_table``); the table it answers must equal
``firmware.law.adaptive.adaptive_table``'s. :data:`FACTORY_SETTINGS` is the default,
:data:`NAMED_SETS` and :func:`seeded_sets` are non-default sets (gamma low and high,
eps small and large, narrow and wide clamps, a high abandonment threshold), each run
over all three sources (:func:`cases_for`).

``python3 -m emulator.testbed.avr.adaptive_equiv [-n N] [--sets K]`` runs N random
vectors plus the other two sources with the factory settings, then K seeded non-default
settings sets besides the named ones (``-n`` / 10 random vectors each), and prints
mismatches and the cycle tables (docs/control.md). This
module imports ``firmware`` (unlike ``equiv``): the adaptive unit has one home.
"""

from __future__ import annotations

import argparse
import math
import random
import sys
from collections.abc import Iterable
from dataclasses import dataclass, field

from emulator.testbed.avr.build import build_harness
from emulator.testbed.avr.runner import AvrHarness, HarnessError
from firmware import adaptive_constants as A
from firmware.law.adaptive import (
    AdaptiveInputs,
    AdaptiveOutputs,
    AdaptiveState,
    AdaptiveTable,
    adaptive_reset,
    adaptive_step,
    adaptive_table,
)
from protocol.messages import SETTINGS_DEFAULTS, SETTINGS_LIMITS

STAGES = A.MIXER_PERIOD
"""Frames of the schedule (docs/control.md): slot ``frame & 3`` is h(e), 3.41 or a mixer stage."""
CHAIN = 2 * STAGES
BATCH = 2000

TABLE_FIELDS = (
    "ada_gamma_q8",
    "ada_eps_ru",
    "ada_lambda_min_q14",
    "ada_lambda_max_q14",
    "ada_abandon_q14",
)
"""The settings the unit's parameter table is made of, in ``adaptive_table``'s order."""
Settings5 = tuple[int, int, int, int, int]
FACTORY_SETTINGS: Settings5 = (
    SETTINGS_DEFAULTS["ada_gamma_q8"],
    SETTINGS_DEFAULTS["ada_eps_ru"],
    SETTINGS_DEFAULTS["ada_lambda_min_q14"],
    SETTINGS_DEFAULTS["ada_lambda_max_q14"],
    SETTINGS_DEFAULTS["ada_abandon_q14"],
)
NAMED_SETS: dict[str, Settings5] = {
    "gamma 0.125/s": (32, 659, 0, 24576, 1638),
    "gamma 16/s (the limit)": (4096, 659, 0, 24576, 1638),
    "gamma 1/256 s^-1, eps 1 RU (both at their lower limits)": (1, 1, 0, 24576, 1),
    "gamma 3.9/s, eps 3 RU, clamps 0..2": (1000, 3, 0, 32767, 1638),
    "gamma 0.5/s, eps 20000 RU, clamps 0.25..1.25, abandon 0.5": (128, 20000, 4096, 20480, 8192),
    "gamma 1/s, eps 32767 RU, clamps 0.9..1.1, abandon 0.95": (256, 32767, 14746, 18022, 15565),
}
"""Non-default settings sets (``TABLE_FIELDS`` order), every one valid (``eeprom.validate``)."""


def seeded_sets(n: int, seed: int = 0) -> dict[str, Settings5]:
    """``n`` random valid settings sets: each field uniform within its protocol limits
    (gamma and eps log-uniform), redrawn until the cross-field rules hold."""
    rng = random.Random(seed)
    out: dict[str, Settings5] = {}

    def logu(name: str) -> int:
        lo, hi = SETTINGS_LIMITS[name]
        return min(hi, max(lo, round(math.exp(rng.uniform(math.log(lo), math.log(hi))))))

    while len(out) < n:
        lo = rng.randint(*SETTINGS_LIMITS["ada_lambda_min_q14"])
        hi = rng.randint(*SETTINGS_LIMITS["ada_lambda_max_q14"])
        ab = rng.randint(*SETTINGS_LIMITS["ada_abandon_q14"])
        if not lo < ab < hi:
            continue
        sets = (logu("ada_gamma_q8"), logu("ada_eps_ru"), lo, hi, ab)
        out[f"seeded {seed}/{len(out)} {sets}"] = sets
    return out


@dataclass
class Case:
    """One step: the state it starts from, its inputs, whether the AVR carries the state,
    and the adaptive settings (``TABLE_FIELDS``) whose table it runs with."""

    source: str
    inp: AdaptiveInputs
    state: AdaptiveState
    carried: bool = False
    settings: Settings5 = FACTORY_SETTINGS


@dataclass
class Report:
    """Mismatches and cycles of one run."""

    vectors: int = 0
    mismatches: list[str] = field(default_factory=list)
    cycles_max: dict[int, int] = field(default_factory=dict)  # stage -> worst
    cycles_sum: dict[int, int] = field(default_factory=dict)
    count: dict[int, int] = field(default_factory=dict)
    worst_case: dict[int, str] = field(default_factory=dict)
    flags_seen: int = 0
    tables: int = 0
    """Settings sets converted on both sides ('p'), each table compared."""
    table_cycles: int = 0
    """The worst cycles of adaptive_set_table."""

    def add_cycles(self, stage: int, cycles: int, source: str) -> None:
        if cycles > self.cycles_max.get(stage, -1):
            self.cycles_max[stage] = cycles
            self.worst_case[stage] = source
        self.cycles_sum[stage] = self.cycles_sum.get(stage, 0) + cycles
        self.count[stage] = self.count.get(stage, 0) + 1

    @property
    def worst(self) -> int:
        return max(self.cycles_max.values()) if self.cycles_max else 0


# ------------------------------------------------------------------ inputs and states
W2_HOVER_Q4 = 210794 * 16


def _rand_inputs(rng: random.Random) -> AdaptiveInputs:
    mode = rng.random()
    inp = AdaptiveInputs()
    if mode < 0.3:  # full C range
        for name, ctype in AdaptiveInputs.FIELDS:
            if ctype == "int16_t":
                v = rng.randint(-32768, 32767)
            elif ctype == "int32_t":
                v = rng.randint(-(2**31), 2**31 - 1)
            else:
                v = rng.choice((0, 1, rng.randint(0, 255)))
            setattr(inp, name, v)
    else:  # near a hover, with random errors
        inp.wdot_q8 = -2511 + int(rng.gauss(0, 200 if mode < 0.6 else 20))
        for name in ("pdot_q8", "qdot_q8", "rdot_q8"):
            setattr(
                inp, name, max(-32768, min(32767, int(rng.gauss(0, 2000 if mode < 0.6 else 60))))
            )
        for i in range(6):
            u = int(W2_HOVER_Q4 * rng.uniform(0.0 if mode < 0.4 else 0.5, 2.6))
            setattr(inp, f"u_q4_{i + 1}", u)
        inp.armed = 1 if rng.random() < 0.97 else 0
        inp.in_air = 1 if rng.random() < 0.8 else 0
        inp.enabled = 1 if rng.random() < 0.85 else 0
        inp.saturated = 1 if rng.random() < 0.1 else 0
    return inp


def _rand_state(rng: random.Random, tab: AdaptiveTable) -> AdaptiveState:
    st = adaptive_reset()
    kind = rng.random()
    for i in range(6):
        if kind < 0.1:
            lam = rng.randint(0, 2 * 4 * tab.abandon_q14)  # near or below abandonment
        elif kind < 0.3 and i == rng.randrange(6):
            lam = rng.choice((0, rng.randint(0, 4 * tab.abandon_q14)))
        else:
            lam = rng.randint(0, tab.lambda_max_q16)
        setattr(st, f"lam_q16_{i + 1}", lam)
    return st


def random_cases(n: int, seed: int = 0, settings: Settings5 = FACTORY_SETTINGS) -> list[Case]:
    """``n`` steps in chains of ``CHAIN`` from random reset-like states (see module doc)."""
    rng = random.Random(seed)
    tab = adaptive_table(*settings)
    cases: list[Case] = []
    st = _rand_state(rng, tab)
    for idx in range(n):
        if idx % CHAIN == 0:
            st = _rand_state(rng, tab)
        inp = _rand_inputs(rng)
        cases.append(Case(f"random #{idx}", inp, st, settings=settings))
        _, st = adaptive_step(inp, st, tab)
    return cases


def _hover(**kw: int) -> AdaptiveInputs:
    inp = AdaptiveInputs(wdot_q8=-2511, armed=1, in_air=1, enabled=1)
    for i in range(6):
        setattr(inp, f"u_q4_{i + 1}", W2_HOVER_Q4)
    for k, v in kw.items():
        setattr(inp, k, v)
    return inp


def branch_cases(settings: Settings5 = FACTORY_SETTINGS) -> list[Case]:
    """Every branch of adaptive_step, each at every mixer stage (see module doc)."""
    tab = adaptive_table(*settings)
    variants: list[tuple[str, list[float], AdaptiveInputs]] = []
    ones = [1.0] * 6
    variants.append(("hover", ones, _hover()))
    variants.append(("disarmed", ones, _hover(armed=0)))
    for gate, val in (("in_air", 0), ("enabled", 0), ("saturated", 1)):
        variants.append((f"gate {gate}={val}", ones, _hover(**{gate: val})))
    variants.append(("lost thrust (clamp low)", [0.0, 1, 1, 1, 1, 1], _hover(wdot_q8=-100)))
    variants.append(("excess thrust (clamp high)", [1.5] * 6, _hover(wdot_q8=-32768)))
    variants.append(
        ("r in the dead zone", ones, _hover(**{f"u_q4_{i + 1}": 300000 for i in range(6)}))
    )
    variants.append(("r = 0", ones, _hover(**{f"u_q4_{i + 1}": 0 for i in range(6)})))
    variants.append(
        ("r at the clamp", [1.5] * 6, _hover(**{f"u_q4_{i + 1}": 2**31 - 1 for i in range(6)}))
    )
    # a reversing rotor (NOT THE HARDWARE): signed commands, the lag through zero
    variants.append(("reversing rotor 4", [0.05, 1, 1, 1, 1, 1], _hover(u_q4_4=-W2_HOVER_Q4 // 3)))
    variants.append(
        ("reverse in the dead zone", ones, _hover(**{f"u_q4_{i + 1}": -300000 for i in range(6)}))
    )
    variants.append(
        ("reverse at the clamp", [1.5] * 6, _hover(**{f"u_q4_{i + 1}": -(2**31) for i in range(6)}))
    )
    variants.append(
        (
            "saturated quotients",
            ones,
            _hover(wdot_q8=32767, pdot_q8=-32768, qdot_q8=32767, rdot_q8=-32768),
        )
    )
    variants.append(("abandoned rotor 3", [1, 1, 0.05, 1, 1, 1], _hover()))
    variants.append(("all abandoned (singular)", [0.05] * 6, _hover()))
    variants.append(("two abandoned", [0.0, 0.0, 1, 1, 1, 1], _hover()))
    variants.append(("clipped entries", [0.11, 0.11, 0.11, 1.5, 0.11, 0.11], _hover()))
    variants.append(("near-singular", [0.1, 0.1, 0.1, 0.1, 0.1, 0.1], _hover()))
    cases: list[Case] = []
    for name, lam, inp in variants:
        st = adaptive_reset()
        for i, v in enumerate(lam):
            setattr(st, f"lam_q16_{i + 1}", round(v * 65536))
        for step in range(2 * STAGES):  # every frame of the schedule, twice (the filters move)
            cases.append(Case(f"branch {name} step {step}", inp, st, settings=settings))
            _, st = adaptive_step(inp, st, tab)
    return cases


def scripted_cases(frames: int = 1024, settings: Settings5 = FACTORY_SETTINGS) -> list[Case]:
    """Flights through time on a noise-free model plant; the AVR carries its state."""
    tab = adaptive_table(*settings)
    import numpy as np

    from firmware.design.adaptive import hexa_e
    from plant.params import HEXA_XL

    e_mat = hexa_e()
    a = 1.0 - math.exp(-1.0 / 128 / HEXA_XL.motor_time_constant_s)
    u = np.full(6, W2_HOVER_Q4 / 16) + np.linalg.pinv(e_mat) @ np.array([0.0, 2.0, -1.0, 0.5])
    cases: list[Case] = []
    for name, k, lam_k in (("step rotor 2 to 0.5", 1, 0.5), ("loss of rotor 5", 4, 0.0)):
        st = adaptive_reset()
        lagged = np.zeros(6)
        for f in range(frames):
            lam = np.ones(6)
            if f >= 128:
                lam[k] = lam_k
            meas = e_mat @ (lam * lagged)
            inp = AdaptiveInputs(
                *[int(round(v * 256)) for v in meas],
                *[int(round(v * 16)) for v in u],
                armed=0 if f == 0 else 1,
                in_air=1,
                enabled=1,
                saturated=0,
            )
            cases.append(
                Case(f"scripted {name} frame {f}", inp, st, carried=f > 0, settings=settings)
            )
            _, st = adaptive_step(inp, st, tab)
            lagged = lagged + a * (u - lagged)
    return cases


def cases_for(settings: Settings5, n_random: int, seed: int = 0) -> list[Case]:
    """All three sources (random, branch, scripted) with the table of ``settings``."""
    return [
        *random_cases(n_random, seed, settings),
        *branch_cases(settings),
        *scripted_cases(settings=settings),
    ]


# ------------------------------------------------------------------ comparison
def set_table(harness: AvrHarness, settings: Settings5, rep: Report) -> None:
    """Convert ``settings`` on the AVR ('p'); its table must be the Python's."""
    import struct

    raw = harness.call("p", struct.pack("<5H", *settings))
    want = adaptive_table(*settings)
    got, cycles = raw[:-4], int.from_bytes(raw[-4:], "little")
    rep.tables += 1
    rep.table_cycles = max(rep.table_cycles, cycles)
    if got != want.to_bytes():
        avr = AdaptiveTable.from_bytes(got)
        diffs = [
            f"table.{n}: py {getattr(want, n)} avr {getattr(avr, n)}"
            for n, _ in AdaptiveTable.FIELDS
            if getattr(want, n) != getattr(avr, n)
        ]
        rep.mismatches.append(f"settings {settings}: " + "; ".join(diffs))


def compare(harness: AvrHarness, cases: Iterable[Case], report: Report | None = None) -> Report:
    """Run ``cases`` on both sides; mismatches and cycles into ``report``. The AVR's table
    is set ('p') before the first case and whenever the settings change (and left so)."""
    rep = report or Report()
    sizes = harness.call("a")
    import struct

    n_in, n_st, n_out = struct.unpack("<HHH", sizes)
    if (n_in, n_st, n_out) != (AdaptiveInputs.SIZE, AdaptiveState.SIZE, AdaptiveOutputs.SIZE):
        raise HarnessError(f"record sizes differ: AVR {(n_in, n_st, n_out)}")
    batch: list[Case] = []
    current: list[Settings5] = []

    def flush() -> None:
        reqs = [
            ("B", c.inp.to_bytes()) if c.carried else ("A", c.inp.to_bytes() + c.state.to_bytes())
            for c in batch
        ]
        replies = harness.call_many(reqs)
        tab = adaptive_table(*batch[0].settings)
        for c, raw in zip(batch, replies, strict=True):
            out, st = adaptive_step(c.inp, c.state, tab)
            want = out.to_bytes() + st.to_bytes()
            got, cycles = raw[:-4], int.from_bytes(raw[-4:], "little")
            rep.vectors += 1
            rep.flags_seen |= out.flags
            rep.add_cycles(c.state.frame if c.inp.armed else -1, cycles, c.source)
            if got != want:
                o2 = AdaptiveOutputs.from_bytes(got[:n_out])
                s2 = AdaptiveState.from_bytes(got[n_out:])
                diffs = [
                    f"out.{n}: py {getattr(out, n)} avr {getattr(o2, n)}"
                    for n, _ in AdaptiveOutputs.FIELDS
                    if getattr(out, n) != getattr(o2, n)
                ] + [
                    f"state.{n}: py {getattr(st, n)} avr {getattr(s2, n)}"
                    for n, _ in AdaptiveState.FIELDS
                    if getattr(st, n) != getattr(s2, n)
                ]
                rep.mismatches.append(f"{c.source}: " + "; ".join(diffs[:6]))
        batch.clear()

    for c in cases:
        if not current or c.settings != current[0]:
            if batch:
                flush()
            set_table(harness, c.settings, rep)
            current[:] = [c.settings]
        batch.append(c)
        if len(batch) >= BATCH:
            flush()
    if batch:
        flush()
    return rep


def recip_check(harness: AvrHarness, values: Iterable[int]) -> tuple[int, int]:
    """``(mismatches, worst cycles)`` of the AVR's recip_norm against firmware.cint."""
    from firmware.cint import recip_norm

    vals = list(values)
    bad, worst = 0, 0
    for i in range(0, len(vals), BATCH):
        chunk = vals[i : i + BATCH]
        replies = harness.call_many([("Q", v.to_bytes(4, "little")) for v in chunk])
        for v, raw in zip(chunk, replies, strict=True):
            r, e, cyc = (
                int.from_bytes(raw[0:2], "little"),
                raw[2],
                int.from_bytes(raw[3:7], "little"),
            )
            bad += (r, e) != recip_norm(v)
            worst = max(worst, cyc)
    return bad, worst


def format_report(rep: Report) -> str:
    lines = [
        f"vectors: {rep.vectors}, settings tables: {rep.tables} (adaptive_set_table worst "
        f"{rep.table_cycles:,} cycles), mismatches: {len(rep.mismatches)}"
    ]
    lines += [f"  {m}" for m in rep.mismatches[:10]]
    lines.append(
        f"| frame (mod {STAGES}) | work besides the lag, model and filters | steps "
        "| mean cycles | worst cycles | worst case |"
    )
    lines.append("|---|---|---|---|---|---|")
    mixer = (
        "snapshot, N2",
        "pivot 1",
        "pivot 2",
        "pivot 3",
        "pivot 4",
        "column scaling G",
        "rows 1-3",
        "rows 4-6, publish",
    )
    work = {-1: "disarmed (reset)"}
    for f in range(STAGES):
        slot = f & 3
        if slot == 0:
            work[f] = "h(e)"
        elif slot == 1:
            work[f] = "3.41 (when the gate is open)"
        else:
            work[f] = f"mixer stage {2 * (f >> 2) + slot - 2}: {mixer[2 * (f >> 2) + slot - 2]}"
    for stage in sorted(rep.cycles_max):
        mean = rep.cycles_sum[stage] / rep.count[stage]
        lines.append(
            f"| {stage if stage >= 0 else '-'} | {work.get(stage, '')} | {rep.count[stage]} | "
            f"{mean:,.0f} | {rep.cycles_max[stage]:,} | {rep.worst_case[stage]} |"
        )
    lines.append(f"worst over all stages: {rep.worst:,} cycles")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python3 -m emulator.testbed.avr.adaptive_equiv")
    ap.add_argument("-n", type=int, default=100_000, help="random vectors (default 100000)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--sets", type=int, default=4, help="seeded non-default settings sets (default 4)"
    )
    args = ap.parse_args(argv)
    elf = build_harness(with_law=True)
    others = {**NAMED_SETS, **seeded_sets(args.sets, args.seed)}
    with AvrHarness(elf) as h:
        rep = compare(h, random_cases(args.n, args.seed))
        compare(h, branch_cases(), rep)
        compare(h, scripted_cases(), rep)
        rep_other = Report()
        for settings in others.values():
            compare(h, cases_for(settings, max(args.n // 10, CHAIN), args.seed), rep_other)
        bad, worst = recip_check(h, range(0x8000, 0x10000))
    print("factory settings", FACTORY_SETTINGS)
    print(format_report(rep))
    print(f"\n{len(others)} non-default settings sets ({', '.join(others)})")
    print(format_report(rep_other))
    print(f"recip_norm: 32768 normalised divisors, {bad} mismatches, worst {worst} cycles")
    return 1 if rep.mismatches or rep_other.mismatches or bad else 0


if __name__ == "__main__":
    sys.exit(main())
