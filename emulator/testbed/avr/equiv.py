"""Flash-equivalence: the Python law and its AVR build, step for step.

The same input vectors go through ``law_step`` in Python (what the emulator
flies) and through the C twin built for the ATmega1284p and executed on
simavr (what would be flashed); every output integer and every field of the
carried state after every step must be equal. The AVR run also measures the
cycles of each step (TIMER1 at clk/1, see ``firmware/avr/harness.c``).

Vector sources (each a list of :class:`Case`):

* :func:`random_cases`: chains of steps from the power-up state
  (``law_reset`` with a random mixer), every input field drawn over its C
  type's full range (mostly uniform, sometimes an edge value: the limits,
  0, +-1), so the states are ones the law itself reaches;
* :func:`edge_cases`: each input field at each of its edge values, on
  nominal on-ground, flying and position-hold inputs, from the reset state
  and from a flying state; plus every field at its minimum / maximum at once;
* :func:`trace_cases`: a per-frame law trace (``law_trace.npz`` written by
  ``fcemu fly``, or a CSV with the same column names), replayed from its
  first state with the state carried by each side itself.

Gain sets: the law reads its 27 state-feedback gains from a RAM table set from the
settings' percentages (``law_gains_t`` / ``LawGains``). :func:`gain_sets` names the
percentage sets a run covers (every gain as designed, seeded random sets with each
percentage drawn in 0..200, and the edge sets of 0 and 200); :func:`set_gain_set`
installs one on both sides (``law_set_gains`` through the harness's ``'k'``, the
Python law's ``set_gains``) and checks that both compute the same table. Cases are
computed on the Python side when they are made, so install the set first.

This module never imports ``firmware``: the law module is passed in.
"""

from __future__ import annotations

import csv
import random
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from emulator.testbed.avr.layout import FieldRange, field_ranges
from emulator.testbed.avr.runner import AvrHarness, HarnessError

#: requests per pipelined batch (bounds memory; each batch is one call_many)
BATCH = 2000

TRACE_NAMES = ("law_trace.npz", "law_trace.csv")
INPUTS_PREFIX = "LawInputs."
STATE_PREFIX = "LawState."


class TraceError(ValueError):
    """A law trace that cannot be read or lacks a column."""


@dataclass
class Case:
    """One law step to check.

    ``state`` is the state the step starts from; ``carried`` means the AVR
    uses the state it carries from its previous step instead of being sent
    ``state`` (the Python side's own carried state is ``state``).
    ``py_out`` / ``py_state`` are the Python results, or ``py_error`` says why
    the Python step has no C-representable result.
    """

    source: str
    index: int
    inputs: Any
    state: Any
    carried: bool
    py_out: Any = None
    py_state: Any = None
    py_error: str | None = None


@dataclass(frozen=True)
class FieldDiff:
    record: str  # "LawOutputs" or "LawState"
    field: str
    python: int
    avr: int


@dataclass
class Mismatch:
    """A step whose AVR results differ from the Python ones."""

    source: str
    index: int
    carried: bool
    inputs: dict[str, int]
    state: dict[str, int]
    python_outputs: dict[str, int] | None
    avr_outputs: dict[str, int]
    python_state: dict[str, int] | None
    avr_state: dict[str, int]
    diffs: list[FieldDiff]
    python_error: str | None = None

    def as_dict(self) -> dict[str, Any]:
        return {
            "source": self.source,
            "index": self.index,
            "carried_state": self.carried,
            "python_error": self.python_error,
            "differing_fields": [d.__dict__ for d in self.diffs],
            "inputs": self.inputs,
            "state_before": self.state,
            "python_outputs": self.python_outputs,
            "avr_outputs": self.avr_outputs,
            "python_state_after": self.python_state,
            "avr_state_after": self.avr_state,
        }


@dataclass
class SourceResult:
    name: str
    vectors: int = 0
    mismatches: int = 0
    cycles_sum: int = 0
    cycles_max: int = 0

    @property
    def cycles_mean(self) -> float:
        return self.cycles_sum / self.vectors if self.vectors else 0.0


@dataclass
class GainSetResult:
    """One gain set installed on both sides: are the two gain tables equal, and what did
    ``law_set_gains`` cost on the AVR."""

    name: str
    pcts: tuple[int, ...]
    equal: bool
    cycles: int
    python_table: dict[str, int]
    avr_table: dict[str, int]


@dataclass
class EquivReport:
    """What one equivalence run found."""

    sources: list[SourceResult] = field(default_factory=list)
    first_mismatch: Mismatch | None = None
    frame_cycles: int = 0  # CPU cycles per law frame (F_CPU / frame rate)
    gain_sets: list[GainSetResult] = field(default_factory=list)

    @property
    def vectors(self) -> int:
        return sum(s.vectors for s in self.sources)

    @property
    def mismatches(self) -> int:
        """Steps that differ, plus gain tables that differ."""
        return sum(s.mismatches for s in self.sources) + sum(
            1 for g in self.gain_sets if not g.equal
        )

    @property
    def cycles_max(self) -> int:
        return max((s.cycles_max for s in self.sources), default=0)

    @property
    def cycles_mean(self) -> float:
        n = self.vectors
        return sum(s.cycles_sum for s in self.sources) / n if n else 0.0

    def as_dict(self) -> dict[str, Any]:
        return {
            "vectors": self.vectors,
            "mismatches": self.mismatches,
            "cycles_per_step": {"mean": round(self.cycles_mean, 1), "max": self.cycles_max},
            "frame_cycles": self.frame_cycles,
            "worst_case_frame_fraction": (
                round(self.cycles_max / self.frame_cycles, 4) if self.frame_cycles else None
            ),
            "sources": [
                {
                    "name": s.name,
                    "vectors": s.vectors,
                    "mismatches": s.mismatches,
                    "cycles_mean": round(s.cycles_mean, 1),
                    "cycles_max": s.cycles_max,
                }
                for s in self.sources
            ],
            "gain_sets": [
                {
                    "name": g.name,
                    "pcts": list(g.pcts),
                    "tables_equal": g.equal,
                    "set_gains_cycles": g.cycles,
                    **({} if g.equal else {"python": g.python_table, "avr": g.avr_table}),
                }
                for g in self.gain_sets
            ],
            "first_mismatch": self.first_mismatch.as_dict() if self.first_mismatch else None,
        }


class Law:
    """The law module's API as this package uses it (``firmware.law`` or a stand-in)."""

    def __init__(self, module: Any):
        self.module = module
        self.Inputs = module.LawInputs
        self.State = module.LawState
        self.Outputs = module.LawOutputs
        self.step: Callable[[Any, Any], tuple[Any, Any]] = module.law_step
        self.reset: Callable[..., Any] = module.law_reset
        self.input_fields: tuple[FieldRange, ...] = field_ranges(self.Inputs)
        self.state_fields: tuple[FieldRange, ...] = field_ranges(self.State)
        self.n_mixers = int(getattr(module, "N_MIXERS", 0)) or _count_mixers(self.reset)
        self.n_gains = int(module.N_GAINS)

    def set_gains(self, pcts: Sequence[int]) -> Any:
        """Install the gain percentages ``pcts`` in the Python law (its ``set_gains``);
        the table (``LawGains``)."""
        table = self.module.gains_for(list(pcts))
        self.module.set_gains(table)
        return table

    def run(self, case: Case) -> None:
        """Fill ``case``'s Python results (or its error)."""
        try:
            out, new = self.step(case.inputs, case.state)
            out.check()
            new.check()
        except (ValueError, ArithmeticError) as exc:
            case.py_error = f"{type(exc).__name__}: {exc}"
            return
        case.py_out, case.py_state = out, new


def _count_mixers(reset: Callable[..., Any]) -> int:
    n = 0
    while n < 64:
        try:
            reset(n)
        except ValueError:
            break
        n += 1
    return max(n, 1)


# ---------------------------------------------------------------- gain sets

GAIN_SEED = 19
"""Default seed of the random gain sets (issue 19)."""
PCT_MAX = 200


def gain_sets(
    n_gains: int, n_random: int = 1, seed: int = GAIN_SEED
) -> list[tuple[str, tuple[int, ...]]]:
    """(name, percentages) of the gain sets a run covers: ``designed`` (every 100), then
    ``n_random`` sets drawn from ``random.Random([seed, k])`` (each percentage uniform in
    0..200), then the two edge sets ``0/200`` and ``200/0`` (alternating 0 and 200)."""
    sets: list[tuple[str, tuple[int, ...]]] = [("designed", (100,) * n_gains)]
    for k in range(n_random):
        rng = random.Random(f"{seed}/{k}")
        sets.append((f"seed {seed}#{k}", tuple(rng.randint(0, PCT_MAX) for _ in range(n_gains))))
    sets.append(("0/200", tuple(0 if i % 2 == 0 else PCT_MAX for i in range(n_gains))))
    sets.append(("200/0", tuple(PCT_MAX if i % 2 == 0 else 0 for i in range(n_gains))))
    return sets


def set_gain_set(
    law: Law, harness: AvrHarness, name: str, pcts: Sequence[int], report: EquivReport | None
) -> GainSetResult:
    """Install ``pcts`` on both sides; the result (the two tables compared, the AVR's
    ``law_set_gains`` cycles), added to ``report`` when given."""
    py = law.set_gains(pcts)
    avr_img, cycles = harness.set_gains(pcts)
    avr = type(py).from_bytes(avr_img) if len(avr_img) == type(py).SIZE else None
    res = GainSetResult(
        name,
        tuple(pcts),
        avr is not None and avr_img == py.to_bytes(),
        cycles,
        _as_dict(py),
        _as_dict(avr) if avr is not None else {},
    )
    if report is not None:
        report.gain_sets.append(res)
    return res


def designed_gains(law: Law, harness: AvrHarness) -> None:
    """Both sides back to the designed gains (every percentage 100)."""
    set_gain_set(law, harness, "designed", (100,) * law.n_gains, None)


# ---------------------------------------------------------------- sources


def _edge_values(f: FieldRange) -> list[int]:
    vals = [f.lo, f.hi, 0, 1, f.lo + 1, f.hi - 1]
    if f.lo < 0:
        vals.append(-1)
    return sorted(set(vals))


def _random_value(rng: random.Random, f: FieldRange) -> int:
    if rng.random() < 0.25:
        return rng.choice(_edge_values(f))
    return rng.randint(f.lo, f.hi)


def random_cases(
    law: Law, n: int, seed: int = 0, chain: int = 16, source: str = "random"
) -> list[Case]:
    """``n`` steps with random inputs, in chains of ``chain`` steps from ``law_reset``
    (Python results with the gain table installed now), named ``source``."""
    rng = random.Random(seed)
    cases: list[Case] = []
    state = None
    for i in range(n):
        if i % chain == 0 or state is None:
            state = law.reset(rng.randrange(law.n_mixers))
        inputs = law.Inputs(*[_random_value(rng, f) for f in law.input_fields])
        case = Case(source, i, inputs, state, carried=False)
        law.run(case)
        cases.append(case)
        state = case.py_state  # None after a Python error: the next chain restarts
    return cases


def _nominal_inputs(law: Law) -> dict[str, dict[str, int]]:
    """Named base input sets: on the ground, flying (attitude), flying with position."""
    ground = {"motors_running": 1, "battery_mv": 14800, "pressure": 6000, "pressure_ground": 6000}
    flying = dict(ground, in_air=1, stick_throttle=500)
    position = dict(flying, pos_valid=1, pos_d_mm=-1000, target_d_mm=-1000)
    names = {f.name for f in law.input_fields}
    return {
        k: {n: v for n, v in d.items() if n in names}
        for k, d in (("ground", ground), ("flying", flying), ("position", position))
    }


def edge_cases(law: Law, source: str = "edge") -> list[Case]:
    """Each input field at each edge value, on three base input sets and two states
    (Python results with the gain table installed now), named ``source``."""
    cases: list[Case] = []
    bases = _nominal_inputs(law)
    reset = law.reset(0)
    # a flying state: a second of nominal flight from reset
    flying_state = reset
    for _ in range(128):
        flying_state = law.step(law.Inputs(**bases["flying"]), flying_state)[1]
    states = [reset, flying_state]
    idx = 0
    for base in bases.values():
        for st in states:
            for f in law.input_fields:
                for v in _edge_values(f):
                    kw = dict(base)
                    kw[f.name] = v
                    cases.append(Case(source, idx, law.Inputs(**kw), st, carried=False))
                    idx += 1
    for st in states:
        for pick in ("lo", "hi"):
            kw = {f.name: getattr(f, pick) for f in law.input_fields}
            cases.append(Case(source, idx, law.Inputs(**kw), st, carried=False))
            idx += 1
    for c in cases:
        law.run(c)
    return cases


def find_traces(paths: Iterable[Path]) -> list[Path]:
    """Trace files named by ``paths``: files as given, directories searched recursively."""
    found: list[Path] = []
    for p in paths:
        p = Path(p)
        if p.is_file():
            found.append(p)
        elif p.is_dir():
            hits = sorted(q for name in TRACE_NAMES for q in p.rglob(name))
            if not hits:
                raise TraceError(f"no {' or '.join(TRACE_NAMES)} under {p}")
            found.extend(hits)
        else:
            raise TraceError(f"{p}: no such file or directory")
    return found


def read_trace(path: Path) -> dict[str, list[int]]:
    """The columns of a law trace (``.npz`` arrays or ``.csv`` with a header row)."""
    path = Path(path)
    try:
        if path.suffix == ".npz":
            import numpy as np

            with np.load(path, allow_pickle=False) as data:
                return {k: [int(x) for x in data[k].tolist()] for k in data.files}
        if path.suffix == ".csv":
            with open(path, newline="") as fh:
                rows = list(csv.reader(fh))
            if not rows:
                raise TraceError(f"{path}: empty CSV")
            head, body = rows[0], rows[1:]
            return {name: [int(r[i]) for r in body] for i, name in enumerate(head)}
    except TraceError:
        raise
    except (OSError, ValueError, KeyError, IndexError) as exc:
        raise TraceError(f"{path}: cannot read the trace ({exc})") from None
    raise TraceError(f"{path}: a law trace is a .npz or .csv file")


def _column(cols: dict[str, list[int]], prefix: str, name: str) -> list[int] | None:
    return cols.get(prefix + name, cols.get(name))


def trace_cases(law: Law, path: Path, name: str | None = None) -> list[Case]:
    """Replay a trace: its inputs, from its first state (or ``law_reset()``), state carried."""
    cols = read_trace(path)
    label = name or str(path)
    inputs_cols = []
    for f in law.input_fields:
        c = _column(cols, INPUTS_PREFIX, f.name)
        if c is None:
            raise TraceError(f"{path}: no column {INPUTS_PREFIX}{f.name} (or {f.name})")
        inputs_cols.append(c)
    n = len(inputs_cols[0])
    if any(len(c) != n for c in inputs_cols):
        raise TraceError(f"{path}: columns of different lengths")
    if n == 0:
        raise TraceError(f"{path}: the trace holds no law step")
    state_cols = [_column(cols, STATE_PREFIX, f.name) for f in law.state_fields]
    if all(c is not None and c for c in state_cols):
        state = law.State(*[c[0] for c in state_cols if c is not None])
    elif any(c is not None for c in state_cols):
        missing = [f.name for f, c in zip(law.state_fields, state_cols, strict=True) if c is None]
        raise TraceError(f"{path}: state columns missing: {', '.join(missing[:5])}")
    else:
        state = law.reset()
    try:
        state.check()
    except ValueError as exc:
        raise TraceError(f"{path}: first state: {exc}") from None
    cases: list[Case] = []
    for i in range(n):
        try:
            inputs = law.Inputs(*[c[i] for c in inputs_cols])
            inputs.check()
        except ValueError as exc:
            raise TraceError(f"{path}: row {i}: {exc}") from None
        case = Case(label, i, inputs, state, carried=i > 0)
        law.run(case)
        cases.append(case)
        if case.py_state is None:
            break  # the Python law has no representable state to carry on from
        state = case.py_state
    return cases


# ---------------------------------------------------------------- comparison


def _as_dict(rec: Any) -> dict[str, int]:
    return dict(zip(rec.columns(), rec.values(), strict=True))


def compare(
    law: Law,
    harness: AvrHarness,
    cases: Sequence[Case],
    report: EquivReport,
    progress: Callable[[int], None] | None = None,
) -> None:
    """Run ``cases`` on the AVR, compare with their Python results, add to ``report``."""
    if not harness.info.have_law:
        raise HarnessError("the harness was built without the law")
    sizes = (harness.info.sizeof_inputs, harness.info.sizeof_state, harness.info.sizeof_outputs)
    want = (law.Inputs.SIZE, law.State.SIZE, law.Outputs.SIZE)
    if sizes != want:
        raise HarnessError(
            f"record sizes differ: AVR (inputs, state, outputs) = {sizes}, Python = {want}; "
            "regenerate firmware/avr/law_constants.h (python3 -m firmware.design --c-header)"
        )
    by_source: dict[str, SourceResult] = {s.name: s for s in report.sources}
    n_out = law.Outputs.SIZE
    n_state = law.State.SIZE
    for start in range(0, len(cases), BATCH):
        batch = cases[start : start + BATCH]
        reqs = [
            ("C", c.inputs.to_bytes())
            if c.carried
            else ("L", c.inputs.to_bytes() + c.state.to_bytes())
            for c in batch
        ]
        replies = harness.call_many(reqs)
        for c, raw in zip(batch, replies, strict=True):
            res = by_source.get(c.source)
            if res is None:
                res = by_source[c.source] = SourceResult(c.source)
                report.sources.append(res)
            cycles = int.from_bytes(raw[n_out + n_state : n_out + n_state + 4], "little")
            res.vectors += 1
            res.cycles_sum += cycles
            res.cycles_max = max(res.cycles_max, cycles)
            if c.py_error is None and raw[: n_out + n_state] == (
                c.py_out.to_bytes() + c.py_state.to_bytes()
            ):
                continue  # equal images: every field is equal
            avr_out = law.Outputs.from_bytes(raw[:n_out])
            avr_state = law.State.from_bytes(raw[n_out : n_out + n_state])
            diffs: list[FieldDiff] = []
            if c.py_error is None:
                for rec, py, avr in (
                    ("LawOutputs", c.py_out, avr_out),
                    ("LawState", c.py_state, avr_state),
                ):
                    for name, pv, av in zip(py.columns(), py.values(), avr.values(), strict=True):
                        if pv != av:
                            diffs.append(FieldDiff(rec, name, pv, av))
            if c.py_error is None and not diffs:
                continue
            res.mismatches += 1
            if report.first_mismatch is None:
                report.first_mismatch = Mismatch(
                    source=c.source,
                    index=c.index,
                    carried=c.carried,
                    inputs=_as_dict(c.inputs),
                    state=_as_dict(c.state),
                    python_outputs=_as_dict(c.py_out) if c.py_out is not None else None,
                    avr_outputs=_as_dict(avr_out),
                    python_state=_as_dict(c.py_state) if c.py_state is not None else None,
                    avr_state=_as_dict(avr_state),
                    diffs=diffs,
                    python_error=c.py_error,
                )
        if progress is not None:
            progress(len(batch))


def format_report(report: EquivReport) -> str:
    """The human-readable report of ``fcemu equiv``."""
    lines = [f"{'source':40s} {'vectors':>8s} {'mismatch':>8s} {'cyc mean':>9s} {'cyc max':>8s}"]
    for s in report.sources:
        name = s.name if len(s.name) <= 40 else "..." + s.name[-37:]
        lines.append(
            f"{name:40s} {s.vectors:8d} {s.mismatches:8d} {s.cycles_mean:9.0f} {s.cycles_max:8d}"
        )
    lines.append(
        f"{'total':40s} {report.vectors:8d} {report.mismatches:8d} "
        f"{report.cycles_mean:9.0f} {report.cycles_max:8d}"
    )
    if report.gain_sets:
        sets = ", ".join(
            f"{g.name} ({'equal' if g.equal else 'TABLES DIFFER'}, {g.cycles} cyc)"
            for g in report.gain_sets
        )
        lines.append(f"gain sets (table on both sides, law_set_gains cycles): {sets}")
    if report.frame_cycles:
        pct = 100.0 * report.cycles_max / report.frame_cycles
        lines.append(
            f"worst-case law step: {report.cycles_max} AVR cycles = {pct:.1f}% of the "
            f"{report.frame_cycles}-cycle frame"
        )
    m = report.first_mismatch
    for g in report.gain_sets:
        if not g.equal:
            lines.append(f"gain set {g.name}: python table {_fmt(g.python_table)}")
            lines.append(f"gain set {g.name}: avr table    {_fmt(g.avr_table)}")
    if m is None:
        if report.mismatches == 0:
            lines.append("equivalent: every output and every carried state field equal")
        return "\n".join(lines)
    lines.append("")
    state_kind = "carried by each side" if m.carried else "sent to both"
    lines.append(f"first mismatch: {m.source} step {m.index} (state {state_kind})")
    if m.python_error:
        lines.append(f"  the Python step has no C-representable result: {m.python_error}")
    for d in m.diffs:
        lines.append(f"  {d.record}.{d.field}: python {d.python}, avr {d.avr}")
    lines.append("  inputs: " + _fmt(m.inputs))
    lines.append("  state before: " + _fmt(m.state))
    if m.python_outputs is not None:
        lines.append("  python outputs: " + _fmt(m.python_outputs))
    lines.append("  avr outputs:    " + _fmt(m.avr_outputs))
    if m.python_state is not None:
        lines.append("  python state after: " + _fmt(m.python_state))
    lines.append("  avr state after:    " + _fmt(m.avr_state))
    return "\n".join(lines)


def _fmt(d: dict[str, int]) -> str:
    return ", ".join(f"{k}={v}" for k, v in d.items())
