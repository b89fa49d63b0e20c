"""Running a sweep on Dask: every run one task, rows stored as they finish, resumable.

Information: :func:`run_sweep` connects to a scheduler (``--scheduler ADDRESS``,
an existing cluster: ``dask scheduler`` and ``dask worker`` processes anywhere,
``docs/sweeps.md``) or starts a ``distributed.LocalCluster`` of ``workers``
single-threaded worker processes on this machine. It submits one task per run
that has no row yet (:func:`.execute.run_task`, which never raises) and stores
each row as its future completes (:class:`.store.Store`). A worker that dies
mid-run loses only that run's attempt: the scheduler reassigns the task
(``distributed.scheduler.allowed-failures`` times; then the run becomes an error
row saying so). Ctrl-C stores every finished row, cancels the rest and says how
to resume (the same command again).

Task keys are ``hexamac-<sweep digest>-<run index>``: the same run submitted
twice to one cluster is one task.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from emulator.testbed.sweep.execute import run_task
from emulator.testbed.sweep.spec import Run, SweepSpec
from emulator.testbed.sweep.store import Store


@dataclass
class SweepOutcome:
    """What one invocation did."""

    total: int
    already_done: int
    flown: int
    failed: int
    interrupted: bool
    wall_s: float
    flight_s: float
    """Emulated seconds flown by the runs of this invocation."""

    @property
    def throughput(self) -> float:
        """Emulated flight-seconds per wall-second."""
        return self.flight_s / self.wall_s if self.wall_s > 0 else 0.0


@contextlib.contextmanager
def client_for(scheduler: str | None, workers: int | None) -> Iterator[Any]:
    """A ``distributed.Client``: to ``scheduler``, or to a new LocalCluster (closed after)."""
    from distributed import Client, LocalCluster

    if scheduler:
        client = Client(scheduler, timeout="20s")
        try:
            yield client
        finally:
            client.close()
        return
    n = workers or os.cpu_count() or 1
    cluster = LocalCluster(
        n_workers=n,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=":0",
        silence_logs=50,  # CRITICAL: a Ctrl-C makes the workers log lost heartbeats
    )
    client = Client(cluster)
    try:
        yield client
    finally:
        client.close()
        cluster.close()


def _error_row(run: Run, exc: BaseException, sweep_id: str) -> dict[str, Any]:
    from emulator.testbed.sweep.execute import base_row

    try:
        row = base_row(run, sweep_id)
    except Exception:  # noqa: BLE001
        row = {"run_index": run.index, "scenario": run.scenario, "seed": run.seed}
    row.update(
        status="error",
        error=f"{type(exc).__name__}: {exc} (the task failed on the cluster)",
        survived=None,
    )
    return row


def _row_of(fut: Any, run: Run, sweep_id: str) -> dict[str, Any]:
    """The row of a finished future (an error row if the task itself failed on the cluster)."""
    try:
        return dict(fut.result())
    except Exception as exc:  # noqa: BLE001 - KilledWorker, a lost scheduler...
        return _error_row(run, exc, sweep_id)


def run_sweep(
    spec: SweepSpec,
    out: Path,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: bool = True,
    on_row: Callable[[dict[str, Any]], None] | None = None,
    limit: int | None = None,
) -> SweepOutcome:
    """Fly every run of ``spec`` that ``out`` has no row for (see the module docstring).

    ``limit``: fly at most this many of the missing runs (for tests and benchmarks).
    """
    from distributed import as_completed

    t0 = time.perf_counter()
    runs = spec.runs()
    store = Store(out, spec.digest, len(runs), spec.text)
    done = store.done()
    todo = [r for r in runs if r.index not in done]
    if limit is not None:
        todo = todo[:limit]
    sweep_id = spec.digest[:12]
    outcome = SweepOutcome(len(runs), len(done), 0, 0, False, 0.0, 0.0)
    if not todo:
        outcome.wall_s = time.perf_counter() - t0
        return outcome
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(runs), initial=len(done), unit="run", desc=spec.name, file=sys.stderr)
    by_key: dict[str, Run] = {}
    try:
        with client_for(scheduler, workers) as client:
            futures = []
            for r in todo:
                key = f"hexamac-{sweep_id}-{r.index}"
                by_key[key] = r
                futures.append(
                    client.submit(
                        run_task, r.to_dict(), spec.timeout_s, sweep_id, key=key, pure=False
                    )
                )
            t_start = time.perf_counter()
            try:
                # a batch = the futures that finished together: stored before waiting again
                for batch in as_completed(futures).batches():
                    for fut in batch:
                        row = _row_of(fut, by_key[fut.key], sweep_id)
                        row["rerun_command"] = rerun_command(spec.path, by_key[fut.key].index)
                        store.add(row, max_age_s=math.inf, max_rows=1 << 30)
                        outcome.flown += 1
                        if row.get("status") != "ok":
                            outcome.failed += 1
                        outcome.flight_s += float(row.get("sim_seconds") or 0.0)
                        if on_row is not None:
                            on_row(row)
                        if bar is not None:
                            el = time.perf_counter() - t_start
                            bar.set_postfix_str(
                                f"failed {outcome.failed}, "
                                f"{outcome.flight_s / max(el, 1e-9):.2f} flight-s/s",
                                refresh=False,
                            )
                            bar.update(1)
                    store.flush()
            except KeyboardInterrupt:
                outcome.interrupted = True
                for f in futures:
                    f.cancel()
    except KeyboardInterrupt:
        outcome.interrupted = True
    finally:
        store.flush()
        if bar is not None:
            bar.close()
    outcome.wall_s = time.perf_counter() - t0
    return outcome


def rerun_command(spec_path: Path, index: int) -> str:
    """The one command that re-flies run ``index`` alone, writing its files."""
    return f"fcemu sweep {spec_path} --only {index} --out runs/sweep-run-{index}"
