"""A search for the law step's worst-case AVR cycles, niche by niche, from reachable states.

Information: the cost table (:mod:`.costs`) charges the worst ``law_step`` over a fixed
sample (2,000 seeded random steps plus the edge vectors). A sample maximum is not a
worst case: the cycles depend on which branches a step takes (mode, saturations,
integrator clamps, mixer reload, the top and idle limits of the mixer), and a random
draw rarely combines the expensive ones. This module searches for the combination.

* **Candidates are reachable.** A candidate is one law step: a start state and the
  inputs. Start states come only from a *pool* of states the law itself produced: each
  ``law_reset(k)`` (every mixer ``k``) and every state a Python ``law_step`` returned
  from a pool state. Each pool entry keeps its provenance (the reset's mixer and the
  input records applied since), so the worst vector is reported as a sequence that
  starts at reset and that anyone can replay (:func:`replay_chain`). Inputs are any
  values of their C types (sensors and sticks can read anything).
* **Niches (MAP-Elites).** Every evaluated step lands in a niche keyed by what it did:
  the law mode of its output, its saturation flags (``FLAG_RANGE``, ``FLAG_TOP``,
  ``FLAG_IDLE``, ``FLAG_ERR_SAT``) and the mixer it loaded (``mixer_select`` 1..7, 0 =
  kept). Each niche keeps its most expensive step. Parents are drawn uniformly over the
  occupied niches, so the search keeps pushing every kind of branch, not only the
  current overall maximum.
* **Variation.** A child changes one to three input fields of its parent (to an edge
  value of the field's C range, a uniform value, or the parent's value plus a small
  step), takes its fields from two parents (uniform crossover), or starts from another
  pool state; its Python step is run first (a step the law refuses is dropped), then
  the whole generation runs on simavr in one pipelined batch (``'L'`` requests, the
  cycle counter of :mod:`.runner`), and every reply is compared with the Python step,
  so the search also extends the flash-equivalence to the vectors it finds.
* **Seeded.** Generation ``g`` draws from ``random.Random([seed, g])``: same seed, same
  search, same result (the cycle counts are deterministic).

Run ``python3 -m emulator.testbed.avr.worst_case [--law NAME] [--generations N]``; with
``--update`` (every law) it rewrites ``firmware/cycle_costs_searched.py`` (the searched
worst per law, read by the cycle-budget checks) and the generated table in
docs/flash_equivalence.md.
"""

from __future__ import annotations

import argparse
import json
import random
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from emulator.testbed.avr import equiv
from emulator.testbed.avr.layout import FieldRange
from emulator.testbed.avr.runner import AvrHarness

FLAG_MASK = 15
"""The saturation flags a niche is keyed by (FLAG_RANGE | FLAG_TOP | FLAG_IDLE | FLAG_ERR_SAT)."""

POOL_MAX = 4096
"""Most start states kept (oldest non-reset entries go first)."""

CHAIN_MAX = 256
"""Longest provenance chain kept for a pool state (steps from reset); longer chains are
not extended, so every reported vector replays in at most this many steps."""

DEFAULT_GENERATIONS = 150
DEFAULT_CHILDREN = 256
DEFAULT_SEED = 1


@dataclass
class PoolState:
    """A reachable start state: ``law_reset(mixer)`` then ``chain`` (input records)."""

    state: Any
    mixer: int
    chain: tuple[Any, ...] = ()


@dataclass
class Elite:
    """The most expensive step found in one niche."""

    cycles: int
    pool_index: int
    inputs: Any
    mode: int
    flags: int


@dataclass
class SearchResult:
    """What the search found (``niches``: key -> its elite)."""

    law: str
    seed: int
    generations: int
    evaluated: int = 0
    refused: int = 0
    mismatches: int = 0
    sample_max: int = 0
    niches: dict[tuple[int, int, int], Elite] = field(default_factory=dict)
    pool: list[PoolState] = field(default_factory=list)
    history: list[int] = field(default_factory=list)
    """The best cycles after each generation (index 0: the seed sample)."""

    @property
    def worst(self) -> Elite:
        return max(self.niches.values(), key=lambda e: e.cycles)

    def chain_of(self, e: Elite) -> tuple[int, list[Any]]:
        """(reset mixer, input records from reset): the last record is the worst step's."""
        p = self.pool[e.pool_index]
        return p.mixer, [*p.chain, e.inputs]

    def as_dict(self) -> dict[str, Any]:
        w = self.worst
        mixer, chain = self.chain_of(w)
        return {
            "law": self.law,
            "seed": self.seed,
            "generations": self.generations,
            "evaluated": self.evaluated,
            "refused_by_python": self.refused,
            "mismatches": self.mismatches,
            "sample_max_cycles": self.sample_max,
            "worst_cycles": w.cycles,
            "worst": {
                "mode": w.mode,
                "flags": w.flags,
                "reset_mixer": mixer,
                "steps_from_reset": len(chain),
                "inputs": _as_dict(w.inputs),
                "chain": [_as_dict(r) for r in chain],
            },
            "niches": [
                {"mode": k[0], "flags": k[1], "mixer_select": k[2], "cycles": e.cycles}
                for k, e in sorted(self.niches.items())
            ],
            "history": self.history,
        }


def _as_dict(rec: Any) -> dict[str, int]:
    return dict(zip(rec.columns(), rec.values(), strict=True))


def _edge(rng: random.Random, f: FieldRange) -> int:
    """One edge value of a field's C range (as ``equiv``'s edge vectors use)."""
    vals = [f.lo, f.hi, 0, 1, f.lo + 1, f.hi - 1] + ([-1] if f.lo < 0 else [])
    return rng.choice(vals)


class Search:
    """One search over one law on one harness (see the module docstring)."""

    def __init__(self, law: equiv.Law, harness: AvrHarness, name: str, seed: int) -> None:
        self.law, self.h = law, harness
        self.fields: tuple[FieldRange, ...] = law.input_fields
        self.names = [f.name for f in self.fields]
        self.n_out, self.n_state = law.Outputs.SIZE, law.State.SIZE
        self.res = SearchResult(law=name, seed=seed, generations=0)
        self.seed = seed
        self.pool = self.res.pool
        for k in range(law.n_mixers):
            self.pool.append(PoolState(law.reset(k), k))
        self._n_resets = len(self.pool)

    # -- evaluation ---------------------------------------------------------------------

    def evaluate(self, cands: Sequence[tuple[int, Any]]) -> int:
        """Run ``cands`` ((pool index, inputs)) in Python and on the AVR; place them in
        their niches and their new states in the pool. Returns how many ran."""
        ok: list[tuple[int, Any, Any, Any]] = []
        for pi, inp in cands:
            try:
                out, new = self.law.step(inp, self.pool[pi].state)
                out.check()
                new.check()
            except (ValueError, ArithmeticError):
                self.res.refused += 1
                continue
            ok.append((pi, inp, out, new))
        if not ok:
            return 0
        reqs = [("L", inp.to_bytes() + self.pool[pi].state.to_bytes()) for pi, inp, _, _ in ok]
        replies: list[bytes] = []
        for i in range(0, len(reqs), equiv.BATCH):
            replies += self.h.call_many(reqs[i : i + equiv.BATCH])
        n = self.n_out + self.n_state
        for (pi, inp, out, new), raw in zip(ok, replies, strict=True):
            if raw[:n] != out.to_bytes() + new.to_bytes():
                self.res.mismatches += 1
            cycles = int.from_bytes(raw[n : n + 4], "little")
            sel = inp.mixer_select if 1 <= inp.mixer_select <= self.law.n_mixers else 0
            key = (int(out.mode), int(out.flags) & FLAG_MASK, int(sel))
            cur = self.res.niches.get(key)
            if cur is None or cycles > cur.cycles:
                self.res.niches[key] = Elite(cycles, pi, inp, key[0], key[1])
            parent = self.pool[pi]
            if len(parent.chain) < CHAIN_MAX:
                self.pool.append(PoolState(new, parent.mixer, (*parent.chain, inp)))
        if len(self.pool) > POOL_MAX:
            self._trim_pool()
        self.res.evaluated += len(ok)
        return len(ok)

    def _trim_pool(self) -> None:
        """Drop the oldest non-reset states no elite starts from (elites keep their index)."""
        keep = {e.pool_index for e in self.res.niches.values()}
        drop = len(self.pool) - POOL_MAX
        new_index: dict[int, int] = {}
        kept: list[PoolState] = []
        for i, p in enumerate(self.pool):
            if drop > 0 and i >= self._n_resets and i not in keep:
                drop -= 1
                continue
            new_index[i] = len(kept)
            kept.append(p)
        self.pool[:] = kept
        for e in self.res.niches.values():
            e.pool_index = new_index[e.pool_index]

    def _flying_second(self) -> None:
        """The edge vectors' second start state: 128 nominal flying steps from reset 0
        (``equiv.edge_cases``), built step by step so that it has its provenance."""
        flying = self.law.Inputs(**equiv._nominal_inputs(self.law)["flying"])
        cur = 0
        for _ in range(128):
            before = len(self.pool)
            self.evaluate([(cur, flying)])
            if len(self.pool) == before:
                return
            cur = len(self.pool) - 1

    # -- variation ----------------------------------------------------------------------

    def _mutate(self, rng: random.Random, inp: Any) -> Any:
        vals = dict(zip(self.names, inp.values(), strict=True))
        for _ in range(rng.randint(1, 3)):
            f = rng.choice(self.fields)
            r = rng.random()
            if r < 0.4:
                v = _edge(rng, f)
            elif r < 0.7:
                v = rng.randint(f.lo, f.hi)
            else:
                step = rng.choice((1, 4, 16, 64, 256, 1024, 4096))
                v = min(f.hi, max(f.lo, vals[f.name] + rng.choice((-step, step))))
            vals[f.name] = v
        return self.law.Inputs(**vals)

    def _cross(self, rng: random.Random, a: Any, b: Any) -> Any:
        pick = [x if rng.random() < 0.5 else y for x, y in zip(a.values(), b.values(), strict=True)]
        return self.law.Inputs(*pick)

    def generation(self, g: int, children: int) -> None:
        rng = random.Random(self.seed * 1_000_003 + g)
        elites = [self.res.niches[k] for k in sorted(self.res.niches)]
        cands: list[tuple[int, Any]] = []
        for _ in range(children):
            e = rng.choice(elites)
            r = rng.random()
            if r < 0.6:
                cands.append((e.pool_index, self._mutate(rng, e.inputs)))
            elif r < 0.8:
                other = rng.choice(elites)
                cands.append((e.pool_index, self._cross(rng, e.inputs, other.inputs)))
            else:  # the same inputs from another reachable state (a state a step produced)
                cands.append((rng.randrange(len(self.pool)), self._mutate(rng, e.inputs)))
        self.evaluate(cands)

    def seed_sample(self, cases: Sequence[equiv.Case]) -> None:
        """Start from the cost table's own sample: its random chains (states the law
        produced from reset) and its edge vectors (from reset and from a flown second)."""
        self._flying_second()
        by_state: dict[bytes, int] = {p.state.to_bytes(): i for i, p in enumerate(self.pool)}
        cands: list[tuple[int, Any]] = []
        for c in cases:
            key = c.state.to_bytes()
            pi = by_state.get(key)
            if pi is None:  # a state of the sample (reached by the law); provenance unknown
                continue
            cands.append((pi, c.inputs))
        self.evaluate(cands)


def search(
    law: equiv.Law,
    harness: AvrHarness,
    name: str = "hexamac",
    generations: int = DEFAULT_GENERATIONS,
    children: int = DEFAULT_CHILDREN,
    seed: int = DEFAULT_SEED,
    seed_cases: Sequence[equiv.Case] = (),
    progress: Callable[[int, SearchResult], None] | None = None,
) -> SearchResult:
    """Search ``generations`` generations of ``children`` steps (module docstring)."""
    s = Search(law, harness, name, seed)
    chains = [c for c in seed_cases if c.source == "random"]
    _seed_random_chains(s, law, chains)
    s.seed_sample([c for c in seed_cases if c.source != "random"])
    if not s.res.niches:  # no seed cases: random steps from every reset
        rng = random.Random(seed)
        s.evaluate(
            [
                (
                    rng.randrange(len(s.pool)),
                    law.Inputs(*[rng.randint(f.lo, f.hi) for f in s.fields]),
                )
                for _ in range(children)
            ]
        )
    s.res.sample_max = max(e.cycles for e in s.res.niches.values())
    s.res.history.append(s.res.sample_max)
    for g in range(generations):
        s.generation(g, children)
        s.res.generations = g + 1
        s.res.history.append(s.res.worst.cycles)
        if progress is not None:
            progress(g + 1, s.res)
    return s.res


def _seed_random_chains(s: Search, law: equiv.Law, chains: Sequence[equiv.Case]) -> None:
    """Replay the sample's random chains (each from a reset) so that their states join the
    pool with provenance; ``equiv.random_cases`` restarts a chain with ``law_reset(k)``."""
    by_reset = {p.state.to_bytes(): i for i, p in enumerate(s.pool[: s._n_resets])}
    cur: int | None = None
    for c in chains:
        key = c.state.to_bytes()
        if key in by_reset:
            cur = by_reset[key]
        if cur is None:
            continue
        before = len(s.pool)
        s.evaluate([(cur, c.inputs)])
        cur = len(s.pool) - 1 if len(s.pool) > before else None


def replay_chain(law: equiv.Law, mixer: int, chain: Sequence[Any]) -> tuple[Any, Any]:
    """The state before the last record of ``chain`` and that record, replayed in Python
    from ``law_reset(mixer)`` (to check a reported vector is reachable)."""
    st = law.reset(mixer)
    for inp in chain[:-1]:
        st = law.step(inp, st)[1]
    return st, chain[-1]


# ---------------------------------------------------------------- report


DOC_BEGIN = "<!-- worst-case:begin (generated by python3 -m emulator.testbed.avr.worst_case"
DOC_END = "<!-- worst-case:end -->"


def markdown(results: Sequence[SearchResult], stamp: str) -> str:
    """The docs table: per law, the sample maximum, the searched worst and its niche."""
    from firmware.law.step import FLAG_ERR_SAT, FLAG_IDLE, FLAG_RANGE, FLAG_TOP

    names = {FLAG_RANGE: "range", FLAG_TOP: "top", FLAG_IDLE: "idle", FLAG_ERR_SAT: "err-sat"}
    modes = ("off", "ground", "attitude", "alt-hold", "position")

    def flags(f: int) -> str:
        return "+".join(n for b, n in names.items() if f & b) or "none"

    lines = [
        f"{DOC_BEGIN}; do not edit) -->",
        f"{stamp}",
        "",
        "| law | sample max (cost table) | searched worst | + cycles | niches | steps run "
        "| worst step: mode, flags, mixer loaded, steps from reset |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in results:
        w = r.worst
        mixer, chain = r.chain_of(w)
        sel = w.inputs.mixer_select
        lines.append(
            f"| {r.law} | {r.sample_max:,} | {w.cycles:,} | {w.cycles - r.sample_max:+,} "
            f"| {len(r.niches)} | {r.evaluated:,} | {modes[w.mode] if w.mode < 5 else w.mode}, "
            f"{flags(w.flags)}, {sel if 1 <= sel <= 7 else 'kept'}, {len(chain)} "
            f"(reset mixer {mixer}) |"
        )
    lines.append(DOC_END)
    return "\n".join(lines)


def module_source(results: Sequence[SearchResult], stamp: str, children: int) -> str:
    """Text of ``firmware/cycle_costs_searched.py``."""
    lines = [
        '"""Worst-case law_step cycles on simavr, found by a search (not a sample maximum).',
        "",
        "GENERATED by ``python3 -m emulator.testbed.avr.worst_case --update``; do not edit.",
        stamp,
        "The search and what it covers: emulator/testbed/avr/worst_case.py and",
        'docs/flash_equivalence.md ("The worst case, searched").',
        '"""',
        "",
        f"SEARCH_SEED = {results[0].seed}",
        f"SEARCH_GENERATIONS = {results[0].generations}",
        f"SEARCH_CHILDREN = {children}",
        "",
        "WORST_LAW_STEP_CYCLES: dict[str, int] = {",
        *[f'    "{r.law}": {r.worst.cycles},' for r in results],
        "}",
        '"""Per law: the most expensive law_step the search found, CPU cycles."""',
        "",
        "SAMPLE_MAX_LAW_STEP_CYCLES: dict[str, int] = {",
        *[f'    "{r.law}": {r.sample_max},' for r in results],
        "}",
        '"""Per law: the fixed set\'s maximum the search started from (cycle_costs_measured)."""',
        "",
    ]
    return "\n".join(lines)


def update_docs(path: Path, table: str) -> None:
    text = path.read_text()
    a, b = text.find(DOC_BEGIN), text.find(DOC_END)
    if a < 0 or b < 0:
        raise SystemExit(f"{path}: no worst-case markers")
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(text[:a] + table + text[b + len(DOC_END) :])
    tmp.replace(path)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python3 -m emulator.testbed.avr.worst_case",
        description="Search for the law step's worst-case AVR cycles (module docstring).",
    )
    ap.add_argument(
        "--law",
        default="all",
        choices=("hexamac", "thesis", "thesis-printed", "all"),
        help="which law's C build to search (default all, one after the other)",
    )
    ap.add_argument(
        "--generations",
        type=int,
        default=DEFAULT_GENERATIONS,
        help=f"generations after the fixed set (default {DEFAULT_GENERATIONS})",
    )
    ap.add_argument(
        "--children",
        type=int,
        default=DEFAULT_CHILDREN,
        help=f"steps per generation (default {DEFAULT_CHILDREN})",
    )
    ap.add_argument("--seed", type=int, default=DEFAULT_SEED, help="search seed (default 1)")
    ap.add_argument("--json", type=Path, help="write the full result (every niche, the chain)")
    ap.add_argument(
        "--update",
        action="store_true",
        help="with --law all: rewrite firmware/cycle_costs_searched.py and the docs table",
    )
    args = ap.parse_args(argv)
    if args.generations < 0 or args.children < 1:
        print("--generations must be >= 0 and --children >= 1", file=sys.stderr)
        return 2
    if args.update and args.law != "all":
        print("--update rewrites every law's entry: give --law all", file=sys.stderr)
        return 2
    from emulator.testbed.avr import costs
    from emulator.testbed.avr.build import avr_source_dir, build_harness
    from firmware.law.laws import LAW_NAMES, law_module_for

    laws = LAW_NAMES if args.law == "all" else (args.law,)
    results: list[SearchResult] = []
    t0 = time.monotonic()
    for name in laws:
        law = equiv.Law(law_module_for(LAW_NAMES.index(name)))
        cases = equiv.random_cases(
            law, costs.COST_RANDOM_VECTORS, seed=costs.COST_SEED
        ) + equiv.edge_cases(law)

        def show(g: int, r: SearchResult, name: str = name) -> None:
            print(
                f"\r{name}: generation {g}/{args.generations}, worst {r.worst.cycles:,} cycles"
                f" ({len(r.niches)} niches, {r.evaluated:,} steps)",
                end="",
                file=sys.stderr,
                flush=True,
            )

        with AvrHarness(build_harness(with_law=True, law=name)) as h:
            r = search(law, h, name, args.generations, args.children, args.seed, cases, show)
        print(file=sys.stderr)
        results.append(r)
        w = r.worst
        print(
            f"{name}: sample max {r.sample_max:,} cycles, searched worst {w.cycles:,} "
            f"({w.cycles - r.sample_max:+,}), {len(r.niches)} niches, {r.evaluated:,} steps, "
            f"{r.mismatches} mismatches"
        )
    if args.json:
        args.json.write_text(json.dumps([r.as_dict() for r in results], indent=1) + "\n")
    if args.update:
        import subprocess

        rev = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=False
        ).stdout.strip()
        stamp = (
            f"Generated {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())} at commit {rev}, "
            f"seed {args.seed}, {args.generations} generations of {args.children} steps "
            f"({time.monotonic() - t0:.0f} s)."
        )
        mod = avr_source_dir().parent / "cycle_costs_searched.py"
        tmp = mod.with_suffix(".py.tmp")
        tmp.write_text(module_source(results, stamp, args.children))
        tmp.replace(mod)
        update_docs(
            avr_source_dir().parents[1] / "docs" / "flash_equivalence.md", markdown(results, stamp)
        )
        print(f"wrote {mod} and the table in docs/flash_equivalence.md")
    return 1 if any(r.mismatches for r in results) else 0


if __name__ == "__main__":
    sys.exit(main())
