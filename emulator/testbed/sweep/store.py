"""The results of a sweep: a Parquet dataset under ``DIR/rows``, one row per run.

Information: ``DIR`` holds

* ``sweep.toml``: the sweep file as it was flown, and ``manifest.json`` (its
  SHA-256, the number of runs, when it was started): a directory belongs to one
  sweep file, and a different one is refused rather than mixed in;
* ``rows/part-<time>-<id>.parquet``: rows as runs finish. Each flush writes a new file
  (to a temporary name, then renamed, so a file under the dataset's name is
  always complete); nothing is ever rewritten. A run is *done* when a row with
  its ``run_index`` exists; resuming flies only the others.

Files may differ in their column types where a column was all-null in one batch;
:func:`read_table` unifies them (``promote_options="permissive"``), and so does
DuckDB's ``read_parquet('DIR/rows/*.parquet', union_by_name = true)``.
"""

from __future__ import annotations

import json
import os
import time
import uuid
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

ROWS = "rows"
MANIFEST = "manifest.json"
SPEC_COPY = "sweep.toml"

FIXED_TYPES: dict[str, pa.DataType] = {
    "run_index": pa.int64(),
    "seed": pa.int64(),
    "sweep_seed": pa.int64(),
    "plant_variation_seed": pa.int64(),
    "seconds_requested": pa.float64(),
    "fault_rotor": pa.int64(),
    "status": pa.string(),
    "error": pa.string(),
    "survived": pa.bool_(),
    "crashed": pa.bool_(),
    "took_off": pa.bool_(),
    "plant_crashed_at_s": pa.float64(),
    # a dict (JSON text) in some rows, null in others: a part file of survivors only
    # would otherwise type it float64 and the parts no longer concatenate
    "crash": pa.string(),
    "params": pa.string(),
    "law_overrides": pa.string(),
    # failure-tolerant control (summary.json, docs/flight.md): null with the baseline law
    "plant_config": pa.string(),
    "lost_rotor": pa.int64(),
    "identified_rotor": pa.int64(),
    "identified_at_s": pa.float64(),
    "lambda_below_0_2_at_s": pa.float64(),
    "lambda_hat_final": pa.string(),
    "lambda_hat_abs_error_final": pa.string(),
    "lambda_hat_mean_abs_error_final": pa.float64(),
}
"""Columns whose type must not depend on a batch's values (nullable ints and bools)."""


class StoreError(ValueError):
    """A results directory that belongs to another sweep or cannot be read."""


def _type_of(col: str, values: list[Any]) -> pa.DataType:
    if col in FIXED_TYPES:
        return FIXED_TYPES[col]
    if col.startswith(("settling_", "plant_", "max_", "disturbance_", "transit_", "fault_")):
        return pa.float64()
    present = [v for v in values if v is not None]
    if not present:
        return pa.float64()
    if all(isinstance(v, bool) for v in present):
        return pa.bool_()
    if all(isinstance(v, int) and not isinstance(v, bool) for v in present):
        return pa.int64()
    if all(isinstance(v, int | float) and not isinstance(v, bool) for v in present):
        return pa.float64()
    return pa.string()


def rows_to_table(rows: list[dict[str, Any]]) -> pa.Table:
    """A table of ``rows`` (the union of their keys, in first-seen order)."""
    cols: list[str] = []
    seen: set[str] = set()
    for r in rows:
        for k in r:
            if k not in seen:
                seen.add(k)
                cols.append(k)
    arrays = []
    fields = []
    for c in cols:
        vals = [r.get(c) for r in rows]
        t = _type_of(c, vals)
        if t == pa.string():
            vals = [
                None if v is None else (v if isinstance(v, str) else json.dumps(v)) for v in vals
            ]
        elif t == pa.float64():
            vals = [None if v is None else float(v) for v in vals]
        arrays.append(pa.array(vals, type=t))
        fields.append(pa.field(c, t))
    return pa.Table.from_arrays(arrays, schema=pa.schema(fields))


class Store:
    """The dataset of one sweep in ``root`` (created, or checked against ``digest``)."""

    def __init__(self, root: Path, digest: str, n_runs: int, spec_text: str) -> None:
        self.root = Path(root)
        self.rows_dir = self.root / ROWS
        man = self.root / MANIFEST
        if man.exists():
            try:
                old = json.loads(man.read_text())
            except (OSError, json.JSONDecodeError) as exc:
                raise StoreError(f"{man}: unreadable ({exc})") from None
            if old.get("spec_sha256") != digest:
                raise StoreError(
                    f"{self.root} holds the results of a different sweep file "
                    f"({old.get('spec', '?')}); use another --out"
                )
        else:
            self.rows_dir.mkdir(parents=True, exist_ok=True)
            (self.root / SPEC_COPY).write_text(spec_text)
            man.write_text(
                json.dumps(
                    {
                        "spec_sha256": digest,
                        "spec": SPEC_COPY,
                        "n_runs": n_runs,
                        "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                    },
                    indent=2,
                )
                + "\n"
            )
        self.rows_dir.mkdir(parents=True, exist_ok=True)
        self._buffer: list[dict[str, Any]] = []
        self._last_flush = time.monotonic()

    def done(self) -> set[int]:
        """Run indices that already have a row."""
        out: set[int] = set()
        for f in sorted(self.rows_dir.glob("*.parquet")):
            out.update(
                int(i) for i in pq.read_table(f, columns=["run_index"])["run_index"].to_pylist()
            )
        return out

    def add(self, row: dict[str, Any], max_age_s: float = 2.0, max_rows: int = 64) -> None:
        """Buffer a row; flush when the buffer is ``max_rows`` long or ``max_age_s`` old."""
        self._buffer.append(row)
        if len(self._buffer) >= max_rows or time.monotonic() - self._last_flush >= max_age_s:
            self.flush()

    def flush(self) -> None:
        """Write the buffered rows as one new part file (atomically)."""
        self._last_flush = time.monotonic()
        if not self._buffer:
            return
        table = rows_to_table(self._buffer)
        name = f"part-{time.time_ns():020d}-{uuid.uuid4().hex[:8]}.parquet"
        tmp = self.rows_dir / f".{name}.tmp"
        pq.write_table(table, tmp)
        os.replace(tmp, self.rows_dir / name)
        self._buffer.clear()


def part_files(root: Path) -> list[Path]:
    """The dataset's part files (``root`` is the sweep's ``--out`` or its ``rows``)."""
    root = Path(root)
    d = root / ROWS if (root / ROWS).is_dir() else root
    return sorted(d.glob("*.parquet"))


def _unify_null_columns(tables: list[pa.Table]) -> list[pa.Table]:
    """A column that is all null in one part file was typed float64 there (no value to
    tell); where another part gives it another type (text, e.g. ``crash_cause`` of a
    part with crashed runs), the null column takes that type, so the parts concatenate."""
    kinds: dict[str, set[pa.DataType]] = {}
    for t in tables:
        for f in t.schema:
            kinds.setdefault(f.name, set()).add(f.type)
    out = []
    for t in tables:
        for i, f in enumerate(t.schema):
            others = kinds[f.name] - {f.type}
            if others and t.column(i).null_count == t.num_rows:
                target = pa.string() if pa.string() in others else sorted(others, key=str)[0]
                t = t.set_column(i, pa.field(f.name, target), pa.nulls(t.num_rows, type=target))
        out.append(t)
    return out


def read_table(root: Path) -> pa.Table:
    """Every row of the dataset, one row per run (the first row of a run wins), by index."""
    files = part_files(root)
    if not files:
        raise StoreError(f"{root}: no results (expected {ROWS}/*.parquet from fcemu sweep)")
    tables = _unify_null_columns([pq.read_table(f) for f in files])
    table = pa.concat_tables(tables, promote_options="permissive")
    idx = table["run_index"].to_pylist()
    first: dict[int, int] = {}
    for pos, i in enumerate(idx):
        first.setdefault(i, pos)
    keep = sorted(first.values(), key=lambda p: idx[p])
    return table.take(pa.array(keep, type=pa.int64()))


def read_pandas(root: Path) -> Any:
    """:func:`read_table` as a pandas DataFrame."""
    return read_table(root).to_pandas()
