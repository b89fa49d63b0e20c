"""Flash-equivalence of the FlightCtrl glue: ``firmware.law.ftc`` in Python and on simavr.

The same vectors go through the Python glue (``ftc_frame``, ``ftc_publish``, which
``firmware/ftc.py``'s ``Ftc.step`` runs in the emulated firmware) and through its C
twin ``firmware/avr/ftc.c`` in the AVR harness; every field of every output record
and of the new state must be equal, and the AVR's cycles of each call are recorded.

Requests (``firmware/avr/harness.c``, docs/flash_equivalence.md): 'G' one
``ftc_frame`` from the state sent with it; 'P' one ``ftc_publish``; 'w' / 'W' the
whole adaptive part of step 6 (``ftc_frame``, ``adaptive_step``, ``ftc_publish``) as
the firmware runs it, with both states carried on the AVR.

Vector sources:

* :func:`random_frame_cases`: chains of ``CHAIN`` frames from a random state (every
  field over its C type's full range, sometimes an edge value or a value of the
  field's domain: sticks at +-1000 and 499/500/501, channels 0..15 and 255, flags
  0/1/255), each next state the Python's;
* :func:`edge_frame_cases`: the R/C switch over stick x channel x signal x held state
  x serial switch (thresholds 499/500/501, channel none 255, channels 16 and 254
  that settings refuse); every ``law_flags`` byte under every gate combination;
  each gate toggled alone from an open hover; extreme ring sums and rate
  differences at the int16 saturation (+-4096 Q12 per frame); the commands at
  their edges;
* :func:`random_publish_cases`: random outputs into random law states;
* :func:`scripted_runs`: synthetic flights through time (arm, take-off, a rotor's
  worth of roll, the R/C switch crossing its threshold, the signal lost, saturated
  frames, disarm and re-arm), serial switch on and off, states carried by the AVR;
* :func:`flight_run` (``--flight``): the glue's inputs of a flown scenario, captured
  with ``Ftc.hook``, replayed the same way.

``python3 -m emulator.testbed.avr.ftc_equiv [-n N] [--flight SCENARIO --seconds S]``
prints the counts, mismatches (the first in full) and the worst cycles.
"""

from __future__ import annotations

import argparse
import random
import struct
import sys
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

from emulator.testbed.avr.build import build_harness
from emulator.testbed.avr.runner import AvrHarness, HarnessError
from firmware import adaptive_constants as A
from firmware import law_constants as LC
from firmware.law.adaptive import adaptive_reset, adaptive_step, adaptive_table
from firmware.law.adaptive_structs import (
    AdaptiveInputs,
    AdaptiveOutputs,
    AdaptiveState,
    FtcInputs,
    FtcState,
)
from firmware.law.ftc import (
    CH_NONE,
    SWITCH_THRESHOLD,
    ftc_frame,
    ftc_publish,
    ftc_reset,
    gyro_rate_q12,
    opposite_rotor,
)
from firmware.law.step import law_reset
from firmware.law.structs import C_TYPES, LawState
from protocol.messages import SETTINGS_DEFAULTS

CHAIN = 8
BATCH = 2000
HOVER_W2_Q4 = 210794 * 16
"""About the hover's omega^2, (rad/s)^2 Q4 (as ``adaptive_equiv``)."""


@dataclass
class FrameCase:
    """One ``ftc_frame``: its inputs and the state it starts from."""

    source: str
    inp: FtcInputs
    st: FtcState


@dataclass
class PublishCase:
    """One ``ftc_publish``: the unit's outputs and the law state they go into."""

    source: str
    out: AdaptiveOutputs
    ls: LawState
    fs: FtcState = field(default_factory=FtcState)


FACTORY_ADAPTIVE: tuple[int, int, int, int, int] = (
    SETTINGS_DEFAULTS["ada_gamma_q8"],
    SETTINGS_DEFAULTS["ada_eps_ru"],
    SETTINGS_DEFAULTS["ada_lambda_min_q14"],
    SETTINGS_DEFAULTS["ada_lambda_max_q14"],
    SETTINGS_DEFAULTS["ada_abandon_q14"],
)
"""The factory adaptive settings (gamma, eps, clamps, abandonment), ``adaptive_table``'s order."""


@dataclass
class PipelineRun:
    """Frames through time from given glue and unit states, carried on both sides, with
    the unit's table of ``settings`` (set on the AVR with 'p' before the run)."""

    name: str
    fs: FtcState
    ada: AdaptiveState
    frames: list[tuple[FtcInputs, LawState]]
    settings: tuple[int, int, int, int, int] = FACTORY_ADAPTIVE


@dataclass
class Report:
    """Counts, mismatches and worst cycles of one run."""

    vectors: dict[str, int] = field(default_factory=dict)
    mismatches: list[str] = field(default_factory=list)
    first_detail: str = ""
    """The first mismatch in full: the vector and both sides' records."""
    worst: dict[str, int] = field(default_factory=dict)
    worst_case: dict[str, str] = field(default_factory=dict)
    cycles_sum: dict[str, int] = field(default_factory=dict)
    cycles_n: dict[str, int] = field(default_factory=dict)
    status_seen: set[int] = field(default_factory=set)
    """Every status byte the Python glue produced (coverage of the gates)."""

    def count(self, kind: str) -> None:
        self.vectors[kind] = self.vectors.get(kind, 0) + 1

    def cycles(self, kind: str, cycles: int, source: str) -> None:
        self.cycles_sum[kind] = self.cycles_sum.get(kind, 0) + cycles
        self.cycles_n[kind] = self.cycles_n.get(kind, 0) + 1
        if cycles > self.worst.get(kind, -1):
            self.worst[kind] = cycles
            self.worst_case[kind] = source

    def mismatch(self, line: str, detail: str) -> None:
        if not self.mismatches:
            self.first_detail = detail
        self.mismatches.append(line)

    @property
    def total(self) -> int:
        return sum(self.vectors.values())


# ------------------------------------------------------------------ values
def _edges(ctype: str) -> list[int]:
    _, lo, hi = C_TYPES[ctype]
    vals = {lo, hi, 0, 1, lo + 1, hi - 1}
    if lo < 0:
        vals.add(-1)
    return sorted(vals)


_DOMAIN: dict[str, tuple[int, ...]] = {
    "stick": (-1000, 1000, 0, SWITCH_THRESHOLD - 1, SWITCH_THRESHOLD, SWITCH_THRESHOLD + 1),
    "ch_adaptive": (*range(16), CH_NONE),
    "law_flags": (0, 1, 2, 4, 7, 8),
    "armed": (0, 1),
    "in_air": (0, 1),
    "rc_ok": (0, 1),
    "serial_on": (0, 1),
    "rc_on": (0, 1),
    "rev_rotor": (0, 1, 2, 3, 4, 5, 6, 7, 255),
    "rev_on": (0, 1, 255),
    "battery_mv": (0, 11999, 12000, 14800, 16000, 17000, 17001),
    "cmd_az_q8": (-2511, -5000, 0),
}


def _value(rng: random.Random, name: str, ctype: str) -> int:
    r = rng.random()
    if r < 0.2:
        return rng.choice(_edges(ctype))
    if r < 0.45 and name in _DOMAIN:
        return rng.choice(_DOMAIN[name])
    if r < 0.6 and name.startswith("w2_q4"):
        return int(HOVER_W2_Q4 * rng.uniform(0.0, 2.6))
    _, lo, hi = C_TYPES[ctype]
    return rng.randint(lo, hi)


def _random_record(rng: random.Random, cls: Any) -> Any:
    return cls(*(_value(rng, name, ctype) for name, ctype in cls.FIELDS))


def _hover_inputs(**kw: int) -> FtcInputs:
    """Open gates in a hover: armed, in the air, no switch channel, nothing saturated."""
    inp = FtcInputs(armed=1, in_air=1, rc_ok=1, ch_adaptive=CH_NONE)
    for i in range(6):
        setattr(inp, f"w2_q4_{i + 1}", HOVER_W2_Q4 + 4000 * i)
    for k, v in kw.items():
        setattr(inp, k, v)
    return inp


# ------------------------------------------------------------------ sources
def random_frame_cases(n: int, seed: int = 0) -> list[FrameCase]:
    """``n`` frames in chains of ``CHAIN`` from random states (module docstring)."""
    rng = random.Random(seed)
    cases: list[FrameCase] = []
    st = ftc_reset()
    for idx in range(n):
        if idx % CHAIN == 0:
            st = _random_record(rng, FtcState)
        inp = _random_record(rng, FtcInputs)
        cases.append(FrameCase(f"random #{idx}", inp, st))
        _, st = ftc_frame(inp, st)
    return cases


def edge_frame_cases() -> list[FrameCase]:
    """The switches, the gates, the flags and the extremes (module docstring)."""
    cases: list[FrameCase] = []
    # the R/C switch and the serial switch
    for stick in (-32768, -1000, -1, 0, 1, 499, 500, 501, 1000, 32767):
        for ch in (0, 1, 15, 16, 254, CH_NONE):
            for rc_ok in (0, 1, 2, 255):
                for held in (0, 1, 7):
                    for serial in (0, 1, 255):
                        st = FtcState(0, 0, 0, serial, held, 0)
                        inp = _hover_inputs(stick=stick, ch_adaptive=ch, rc_ok=rc_ok)
                        cases.append(
                            FrameCase(
                                f"switch stick {stick} ch {ch} rc_ok {rc_ok} held {held} "
                                f"serial {serial}",
                                inp,
                                st,
                            )
                        )
    # every flags byte under every gate combination
    for flags in range(256):
        for armed in (0, 1, 255):
            for in_air in (0, 1, 255):
                inp = _hover_inputs(law_flags=flags, armed=armed, in_air=in_air)
                cases.append(
                    FrameCase(f"flags {flags} armed {armed} in_air {in_air}", inp, ftc_reset())
                )
    # each gate toggled alone from an open hover
    gates: list[tuple[str, FtcInputs, FtcState]] = [
        ("open", _hover_inputs(), ftc_reset()),
        ("disarmed", _hover_inputs(armed=0), ftc_reset()),
        ("on the ground", _hover_inputs(in_air=0), ftc_reset()),
        ("serial off", _hover_inputs(), FtcState(0, 0, 0, 0, 1, 0)),
        ("rc switch off", _hover_inputs(ch_adaptive=4, stick=-1000), ftc_reset()),
        ("rc lost, held off", _hover_inputs(ch_adaptive=4, rc_ok=0), FtcState(0, 0, 0, 1, 0, 0)),
        ("saturated (top)", _hover_inputs(law_flags=2), ftc_reset()),
    ]
    cases += [FrameCase(f"gate {name}", inp, st) for name, inp, st in gates]
    # extreme ring sums and rate differences
    sums = _edges("int16_t")
    for g in sums:
        for prev in (-32768, -1, 0, 32767):
            inp = _hover_inputs(gyro_roll=g, gyro_pitch=-g if g > -32768 else 0, gyro_yaw=g)
            st = FtcState(prev, -prev if prev > -32768 else 32767, prev, 1, 1, 0)
            cases.append(FrameCase(f"ring sums {g} prev {prev}", inp, st))
        cases.append(FrameCase(f"acc_z {g}", _hover_inputs(acc_z=g), ftc_reset()))
    for g in (0, 1000, -1000, 20000, -20000):
        rate = gyro_rate_q12(g)
        for d in (4095, 4096, -4096, -4097, 0, 1, -1):
            prev = max(-32768, min(32767, rate - d))
            st = FtcState(prev, prev, prev, 1, 1, 0)
            inp = _hover_inputs(gyro_roll=g, gyro_pitch=g, gyro_yaw=g)
            cases.append(FrameCase(f"rate difference {d} at sum {g}", inp, st))
    # the reversible rotor mixed signed (NOT THE HARDWARE): every rotor, the abandoned
    # mixers' rows (MIXERS[1 + opposite]) and random ones, commands and battery at edges
    rng = random.Random(16)
    for n in range(1, 8):
        for case in range(40):
            opp = opposite_rotor(n) if n <= 6 else 1
            base = opp * 24 if n <= 6 else 0  # MIXERS[i]: propeller i abandoned
            row = [LC.MIXERS[base + 4 * ((n if n <= 6 else 1) - 1) + j] for j in range(4)]
            if case >= 20:
                row = [rng.choice(_edges("int16_t") + [rng.randint(-32768, 32767)]) for _ in row]
            st = ftc_reset()
            st.rev_on, st.rev_rotor = (1, n)
            st.rev_m0, st.rev_m1, st.rev_m2, st.rev_m3 = row
            cmd = [rng.choice((-2511, -4000, 0, -32768, 32767, rng.randint(-3000, 3000)))
                   for _ in range(4)]  # fmt: skip
            inp = _hover_inputs(
                rev_rotor=n,
                cmd_az_q8=cmd[0],
                cmd_pdot_q8=cmd[1],
                cmd_qdot_q8=cmd[2],
                cmd_rdot_q8=cmd[3],
                battery_mv=rng.choice(_DOMAIN["battery_mv"]),
            )
            cases.append(FrameCase(f"reversible rotor {n} #{case}", inp, st))
    # the commands at their edges
    for w in _edges("int32_t"):
        inp = _hover_inputs(**{f"w2_q4_{i + 1}": w for i in range(6)})
        cases.append(FrameCase(f"w2_q4 all {w}", inp, ftc_reset()))
        for i in range(6):
            inp = _hover_inputs(**{f"w2_q4_{i + 1}": w})
            cases.append(FrameCase(f"w2_q4_{i + 1} {w}", inp, ftc_reset()))
    return cases


def random_publish_cases(n: int, seed: int = 0) -> list[PublishCase]:
    """``n`` random unit outputs into random law states (full C ranges)."""
    rng = random.Random(seed)
    cases = [PublishCase("nominal", AdaptiveOutputs(), law_reset(), ftc_reset())]
    for idx in range(n):
        out = _random_record(rng, AdaptiveOutputs)
        ls = _random_record(rng, LawState)
        fs = _random_record(rng, FtcState)
        cases.append(PublishCase(f"publish #{idx}", out, ls, fs))
    # the reversible rotor's decision at its threshold, every rotor (NOT THE HARDWARE)
    for n in range(0, 8):
        for lam in (0, 1, A.REVERSE_BELOW_Q14 - 1, A.REVERSE_BELOW_Q14, 1 << 14, -32768):
            out = _random_record(rng, AdaptiveOutputs)
            for i in range(6):
                setattr(out, f"lam_q14_{i + 1}", lam)
            fs = _random_record(rng, FtcState)
            fs.rev_rotor = n
            cases.append(PublishCase(f"publish rotor {n} lambda {lam}", out, law_reset(), fs))
    return cases


def _script(frames: int, seed: int) -> list[tuple[FtcInputs, LawState]]:
    rng = random.Random(seed)
    ls = law_reset()
    out: list[tuple[FtcInputs, LawState]] = []
    for f in range(frames):
        armed = 1 if 4 <= f < 380 or f >= 400 else 0
        in_air = 1 if 40 <= f < 370 or f >= 440 else 0
        # a rotor's worth of roll after frame 100 (the sum drifts as the vehicle rolls)
        roll = int(rng.gauss(0, 30)) + (min(f - 100, 200) * 6 if f > 100 else 0)
        stick = -1000 + 10 * f if f < 200 else 1000 - 10 * (f - 200)
        stick = max(-1000, min(1000, stick))
        if f in (150, 151, 152, 250, 251, 252):  # the threshold itself
            stick = SWITCH_THRESHOLD - 151 + f if f < 200 else SWITCH_THRESHOLD + 251 - f
        inp = FtcInputs(
            gyro_roll=max(-32768, min(32767, roll)),
            gyro_pitch=int(rng.gauss(0, 30)),
            gyro_yaw=int(rng.gauss(0, 20)),
            acc_z=int(rng.gauss(0, 120)) + (300 if f > 100 else 0),
            law_flags=2 if 300 <= f < 310 else (4 if f % 97 == 0 else 0),
            armed=armed,
            in_air=in_air,
            rc_ok=0 if 320 <= f < 340 else 1,
            ch_adaptive=CH_NONE if f < 120 else 5,
            stick=stick if not 320 <= f < 340 else 0,
        )
        for i in range(6):
            w = HOVER_W2_Q4 + int(rng.gauss(0, 40000)) + (80000 * (i - 2) if f > 100 else 0)
            setattr(inp, f"w2_q4_{i + 1}", max(0, w))
        ls = ls.copy()
        ls.phi_q19 = f * 1000  # not the mixer: must come back unchanged
        ls.mode = f & 3
        out.append((inp, ls))
    return out


SCRIPTED_SETTINGS: tuple[int, int, int, int, int] = (96, 250, 1000, 28000, 2500)
"""A non-default adaptive settings set the scripted flight "serial on" is also flown with:
gamma 0.375/s, eps 250 RU, clamps 0.061..1.71, abandonment 0.153."""


def scripted_runs(frames: int = 512) -> list[PipelineRun]:
    """Synthetic flights (module docstring), serial switch on and off, the first again with
    the non-default :data:`SCRIPTED_SETTINGS`, and one with a reversible rotor 4 (NOT THE
    HARDWARE) whose opposite, rotor 1, starts abandoned."""
    runs = []
    for name, serial in (("serial on", 1), ("serial off", 0)):
        fs = ftc_reset()
        fs.serial_on = serial
        runs.append(PipelineRun(f"scripted {name}", fs, adaptive_reset(), _script(frames, serial)))
    fs = ftc_reset()
    runs.append(
        PipelineRun(
            f"scripted serial on, settings {SCRIPTED_SETTINGS}",
            fs,
            adaptive_reset(),
            _script(frames, 1),
            SCRIPTED_SETTINGS,
        )
    )
    ada = adaptive_reset()
    ada.lam_q16_1 = 3000  # 0.046: abandoned, and below REVERSE_BELOW: rotor 4 goes signed
    script = _script(frames, 2)
    rng = random.Random(4)
    for f, (inp, _) in enumerate(script):
        if f < 4:  # armed from the start, so the abandoned estimate is not reset at once
            inp.armed = inp.in_air = 1
        inp.rev_rotor = 4
        inp.battery_mv = 15000
        inp.cmd_az_q8 = -2511 + int(rng.gauss(0, 100))
        inp.cmd_pdot_q8 = int(rng.gauss(0, 300))
        inp.cmd_qdot_q8 = int(rng.gauss(0, 600)) + (1500 if (f // 50) & 1 else -1500)
        inp.cmd_rdot_q8 = int(rng.gauss(0, 200))
    runs.append(PipelineRun("scripted reversible rotor 4", ftc_reset(), ada, script))
    return runs


def flight_run(
    scenario: str, seconds: float, seed: int = 0, settings: dict[str, int] | None = None
) -> PipelineRun:
    """The glue's every frame of ``scenario`` flown to ``seconds`` after its trial start (as
    ``fcemu fly --seconds``; the adaptive controller if the scenario names the baseline),
    captured by ``Ftc.hook``; ``settings``: fields put into the controller's factory
    settings and programmed into the EEPROM (as ``fcemu fly --params``), e.g. a gamma."""
    from emulator.testbed.flight import backend, runner
    from emulator.testbed.flight.scenarios import get

    sc = get(scenario)
    controller = sc.controller if sc.controller != "baseline" else "adaptive"
    kw: dict[str, Any] = {}
    if sc.reversible_rotor:  # NOT THE HARDWARE: the plant and the board's build option
        kw["params"] = backend.plant_params(sc)
    if settings:
        from firmware import eeprom

        values = eeprom.defaults(backend.CONTROLLER_FACTORY[controller]).as_dict()
        values.update(settings)
        kw["eeprom_image"] = eeprom.make_image(eeprom.Settings(values))
    be = backend.RigBackend(seed=seed, controller=controller, **kw)
    frames: list[tuple[FtcInputs, LawState]] = []
    start: list[tuple[FtcState, AdaptiveState]] = []

    def hook(inp: FtcInputs, fs: FtcState, ada: AdaptiveState, ls: Any) -> None:
        if not start:
            start.append((fs.copy(), ada.copy()))
        frames.append((inp.copy(), ls.copy()))

    be.rig.fw.ftc.hook = hook
    try:
        runner.fly(be, sc, seconds=sc.trial_start_s + seconds, seed=seed)
        if be.rig.fw.ftc.hook is not hook:  # a reset made a new firmware: the capture stopped
            raise HarnessError(f"{scenario}: the firmware reset during the flight")
    finally:
        be.close()
    if not start:
        raise HarnessError(f"{scenario}: the adaptive glue never ran")
    st = be.rig.fw.settings
    settings = (
        st.ada_gamma_q8,
        st.ada_eps_ru,
        st.ada_lambda_min_q14,
        st.ada_lambda_max_q14,
        st.ada_abandon_q14,
    )
    return PipelineRun(f"flight {scenario} seed {seed}", start[0][0], start[0][1], frames, settings)


# ------------------------------------------------------------------ comparison
def _signed(st: FtcState) -> bool:
    """The glue mixes the reversible rotor signed in a frame from ``st`` (NOT THE HARDWARE):
    its cycles are counted apart ("reversible"), the hardware build never runs that path."""
    return bool(st.rev_on) and 1 <= st.rev_rotor <= 6


def check_sizes(harness: AvrHarness) -> None:
    """The AVR's record sizes equal the Python's (else :class:`HarnessError`)."""
    got = struct.unpack("<6H", harness.call("g"))
    want = (
        FtcInputs.SIZE,
        FtcState.SIZE,
        AdaptiveInputs.SIZE,
        AdaptiveOutputs.SIZE,
        AdaptiveState.SIZE,
        LawState.SIZE,
    )
    if got != want:
        raise HarnessError(f"record sizes differ: AVR {got}, Python {want}")


def _diffs(prefix: str, cls: Any, py: Any, avr_raw: bytes) -> list[str]:
    avr = cls.from_bytes(avr_raw)
    return [
        f"{prefix}.{n}: py {getattr(py, n)} avr {getattr(avr, n)}"
        for n, _ in cls.FIELDS
        if getattr(py, n) != getattr(avr, n)
    ]


def _fields(rec: Any) -> str:
    return ", ".join(f"{n}={v}" for (n, _), v in zip(rec.FIELDS, rec.values(), strict=True))


def _batches(items: Sequence[Any]) -> Iterable[Sequence[Any]]:
    for i in range(0, len(items), BATCH):
        yield items[i : i + BATCH]


def compare_frames(harness: AvrHarness, cases: Sequence[FrameCase], rep: Report) -> Report:
    """Each case through ``ftc_frame`` on both sides ('G')."""
    n_ada = AdaptiveInputs.SIZE
    for batch in _batches(cases):
        replies = harness.call_many(("G", c.inp.to_bytes() + c.st.to_bytes()) for c in batch)
        for c, raw in zip(batch, replies, strict=True):
            ada, st = ftc_frame(c.inp, c.st)
            kind = "frame reversible" if _signed(c.st) else "frame"
            rep.count(kind)
            rep.status_seen.add(st.status)
            rep.cycles(kind, int.from_bytes(raw[-4:], "little"), c.source)
            got = raw[:-4]
            if got != ada.to_bytes() + st.to_bytes():
                diffs = _diffs("ada", AdaptiveInputs, ada, got[:n_ada]) + _diffs(
                    "state", FtcState, st, got[n_ada:]
                )
                rep.mismatch(
                    f"{c.source}: " + "; ".join(diffs[:6]),
                    f"{c.source}\n  inputs: {_fields(c.inp)}\n  state: {_fields(c.st)}\n  "
                    + "\n  ".join(diffs),
                )
    return rep


def compare_publish(harness: AvrHarness, cases: Sequence[PublishCase], rep: Report) -> Report:
    """Each case through ``ftc_publish`` on both sides ('P')."""
    for batch in _batches(cases):
        replies = harness.call_many(
            ("P", c.out.to_bytes() + c.ls.to_bytes() + c.fs.to_bytes()) for c in batch
        )
        for c, raw in zip(batch, replies, strict=True):
            want, want_fs = ftc_publish(c.out, c.ls, c.fs)
            kind = "publish reversible" if want_fs.rev_on else "publish"
            rep.count(kind)
            rep.cycles(kind, int.from_bytes(raw[-4:], "little"), c.source)
            if raw[:-4] != want.to_bytes() + want_fs.to_bytes():
                n_ls = LawState.SIZE
                diffs = _diffs("law_state", LawState, want, raw[:n_ls]) + _diffs(
                    "ftc_state", FtcState, want_fs, raw[n_ls:-4]
                )
                rep.mismatch(
                    f"{c.source}: " + "; ".join(diffs[:6]), c.source + "\n  " + "\n  ".join(diffs)
                )
    return rep


def compare_pipeline(harness: AvrHarness, run: PipelineRun, rep: Report) -> Report:
    """``run``'s frames through glue, unit and publish, states carried on both sides ('w', 'W')."""
    harness.call("w", run.fs.to_bytes() + run.ada.to_bytes())
    tab = adaptive_table(*run.settings)
    got_tab = harness.call("p", struct.pack("<5H", *run.settings))[:-4]
    if got_tab != tab.to_bytes():
        rep.mismatch(f"{run.name}: the AVR's table of {run.settings} differs", got_tab.hex())
        return rep
    fs, ada_st = run.fs, run.ada
    sizes = [AdaptiveInputs, AdaptiveOutputs, LawState, FtcState, AdaptiveState]
    for start in range(0, len(run.frames), BATCH):
        batch = run.frames[start : start + BATCH]
        replies = harness.call_many(("W", inp.to_bytes() + ls.to_bytes()) for inp, ls in batch)
        for k, ((inp, ls), raw) in enumerate(zip(batch, replies, strict=True)):
            source = f"{run.name} frame {start + k}"
            rev = " reversible" if _signed(fs) or inp.rev_rotor else ""
            ada_in, fs = ftc_frame(inp, fs)
            out, ada_st = adaptive_step(ada_in, ada_st, tab)
            new_ls, fs = ftc_publish(out, ls, fs)
            recs = [ada_in, out, new_ls, fs, ada_st]
            rep.count("pipeline")
            rep.status_seen.add(fs.status)
            body, tail = raw[:-12], raw[-12:]
            c_frame, c_unit, c_pub = struct.unpack("<3I", tail)
            rep.cycles(f"pipeline glue (frame + publish){rev}", c_frame + c_pub, source)
            rep.cycles("pipeline adaptive_step", c_unit, source)
            rep.cycles(f"pipeline total{rev}", c_frame + c_unit + c_pub, source)
            if body != b"".join(r.to_bytes() for r in recs):
                diffs: list[str] = []
                off = 0
                for cls, rec in zip(sizes, recs, strict=True):
                    diffs += _diffs(cls.__name__, cls, rec, body[off : off + cls.SIZE])
                    off += cls.SIZE
                rep.mismatch(
                    f"{source}: " + "; ".join(diffs[:6]),
                    f"{source}\n  inputs: {_fields(inp)}\n  " + "\n  ".join(diffs),
                )
                return rep  # the carried states differ from here on: one report is enough
    return rep


def run_all(
    harness: AvrHarness,
    n_random: int,
    seed: int = 0,
    n_publish: int = 500,
    runs: Sequence[PipelineRun] = (),
) -> Report:
    """Every source of the module docstring; ``runs`` besides the scripted ones."""
    check_sizes(harness)
    rep = Report()
    compare_frames(harness, random_frame_cases(n_random, seed), rep)
    compare_frames(harness, edge_frame_cases(), rep)
    compare_publish(harness, random_publish_cases(n_publish, seed), rep)
    for run in [*scripted_runs(), *runs]:
        compare_pipeline(harness, run, rep)
    return rep


def format_report(rep: Report) -> str:
    counts = ", ".join(f"{k} {v:,}" for k, v in rep.vectors.items())
    lines = [f"vectors: {rep.total:,} ({counts}), mismatches: {len(rep.mismatches)}"]
    lines += [f"  {m}" for m in rep.mismatches[:10]]
    if rep.first_detail:
        lines.append("first mismatch in full:\n  " + rep.first_detail)
    lines.append("| call | calls | mean cycles | worst cycles | worst case |")
    lines.append("|---|---|---|---|---|")
    for kind in rep.worst:
        mean = rep.cycles_sum[kind] / rep.cycles_n[kind]
        lines.append(
            f"| {kind} | {rep.cycles_n[kind]:,} | {mean:,.0f} | {rep.worst[kind]:,} "
            f"| {rep.worst_case[kind]} |"
        )
    glue = rep.worst.get("frame", 0) + rep.worst.get("publish", 0)
    lines.append(f"glue worst (ftc_frame + ftc_publish, separately): {glue:,} cycles")
    rev = max(rep.worst.get("frame reversible", 0), rep.worst.get("frame", 0)) + max(
        rep.worst.get("publish reversible", 0), rep.worst.get("publish", 0)
    )
    lines.append(f"glue worst with a reversible rotor (NOT THE HARDWARE): {rev:,} cycles")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python3 -m emulator.testbed.avr.ftc_equiv")
    ap.add_argument("-n", type=int, default=20_000, help="random frames (default 20000)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--flight", action="append", default=[], metavar="SCENARIO")
    ap.add_argument("--seconds", type=float, default=3.0, help="trial seconds per --flight")
    args = ap.parse_args(argv)
    if args.n < 0:
        ap.error("-n must be >= 0")
    try:
        runs = [flight_run(name, args.seconds, args.seed) for name in args.flight]
    except KeyError as exc:
        print(f"ftc_equiv: {exc}", file=sys.stderr)
        return 2
    elf = build_harness(with_law=True)
    with AvrHarness(elf) as h:
        rep = run_all(h, args.n, args.seed, runs=runs)
    print(format_report(rep))
    return 1 if rep.mismatches else 0


if __name__ == "__main__":
    sys.exit(main())
