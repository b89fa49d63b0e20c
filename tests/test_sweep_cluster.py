"""A sweep on a separately started Dask cluster (scheduler + 2 workers on 127.0.0.1):
the same rows as on a LocalCluster; a worker killed mid-sweep loses no row; Ctrl-C, then
the same command, flies only the missing runs.

Every process is started on 127.0.0.1 with bounded waits and killed at the end.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from emulator.testbed.sweep import spec as sp
from emulator.testbed.sweep.driver import run_sweep
from emulator.testbed.sweep.store import part_files, read_pandas
from tests.test_sweep_run import TINY, comparable

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parent.parent


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + (
        os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else ""
    )
    return env


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _wait_for(pred, timeout_s: float, what: str) -> None:
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if pred():
            return
        time.sleep(0.2)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")


def _kill(p: subprocess.Popen) -> None:
    if p.poll() is None:
        p.kill()
    with contextlib.suppress(subprocess.TimeoutExpired):
        p.wait(timeout=20)


class Cluster:
    """``dask scheduler`` and ``dask worker`` processes on 127.0.0.1."""

    def __init__(self, tmp: Path, n_workers: int = 2) -> None:
        self.port = _free_port()
        self.address = f"tcp://127.0.0.1:{self.port}"
        self.procs: list[subprocess.Popen] = []
        self.workers: list[subprocess.Popen] = []
        log = open(tmp / "cluster.log", "w")  # noqa: SIM115 - closed with the processes
        self.log = log
        dask = [sys.executable, "-m", "dask"]
        self.procs.append(
            subprocess.Popen(
                [
                    *dask,
                    "scheduler",
                    "--host",
                    "127.0.0.1",
                    "--port",
                    str(self.port),
                    "--no-dashboard",
                    "--no-show",
                ],
                stdout=log,
                stderr=subprocess.STDOUT,
                env=_env(),
                cwd=tmp,
            )  # fmt: skip
        )
        for k in range(n_workers):
            w = subprocess.Popen(
                [*dask, "worker", self.address, "--host", "127.0.0.1", "--nthreads", "1",
                 "--no-nanny", "--no-dashboard", "--name", f"w{k}", "--death-timeout", "60"],
                stdout=log, stderr=subprocess.STDOUT, env=_env(), cwd=tmp,
            )  # fmt: skip
            self.procs.append(w)
            self.workers.append(w)
        from distributed import Client

        t_end = time.monotonic() + 90
        while True:
            try:
                with Client(self.address, timeout="5s") as c:
                    c.wait_for_workers(n_workers, timeout=max(1.0, t_end - time.monotonic()))
                break
            except OSError:
                if time.monotonic() > t_end:
                    raise
                time.sleep(0.5)

    def close(self) -> None:
        for p in reversed(self.procs):
            _kill(p)
        self.log.close()


@pytest.fixture
def cluster(tmp_path) -> Iterator[Cluster]:
    c = Cluster(tmp_path)
    try:
        yield c
    finally:
        c.close()


def test_the_same_rows_on_a_separate_cluster_as_on_a_local_cluster(tmp_path, cluster):
    f = tmp_path / "tiny.toml"
    f.write_text(TINY)
    spec = sp.load(f)
    local = run_sweep(spec, tmp_path / "local", workers=2, progress=False)
    remote = run_sweep(spec, tmp_path / "remote", scheduler=cluster.address, progress=False)
    assert local.flown == remote.flown == 4 and local.failed == remote.failed == 0
    a, b = comparable(read_pandas(tmp_path / "local")), comparable(read_pandas(tmp_path / "remote"))
    assert a.equals(b), a.compare(b) if a.shape == b.shape else (a.shape, b.shape)


def test_a_worker_killed_mid_sweep_loses_no_row_and_the_sweep_completes(tmp_path, cluster):
    f = tmp_path / "tiny.toml"
    f.write_text(TINY.replace("samples = 2", "samples = 3"))  # 6 runs
    killed: list[int] = []

    def on_row(_row) -> None:
        if not killed:
            victim = cluster.workers[0]
            victim.send_signal(signal.SIGKILL)
            killed.append(victim.pid)

    out = run_sweep(
        sp.load(f), tmp_path / "out", scheduler=cluster.address, progress=False, on_row=on_row
    )
    assert killed
    df = read_pandas(tmp_path / "out")
    assert sorted(df["run_index"]) == list(range(6))
    assert out.flown == 6
    assert (df["status"] == "ok").all(), df[["run_index", "status", "error"]]


def test_ctrl_c_then_the_same_command_flies_only_the_missing_runs(tmp_path):
    f = tmp_path / "tiny.toml"
    f.write_text(TINY.replace("samples = 2", "samples = 3"))  # 6 runs
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "emulator.testbed.cli", "sweep", str(f), "--out", str(out),
           "--workers", "1", "--quiet"]  # fmt: skip
    p = subprocess.Popen(cmd, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        _wait_for(lambda: part_files(out), 240, "the first row")
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=120)
    finally:
        _kill(p)
    assert p.returncode == 130, err
    assert "run the same command again" in err
    before = len(read_pandas(out))
    assert 1 <= before < 6
    done = subprocess.run(cmd, env=_env(), capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    assert f"6 of 6 runs done ({before} before, {6 - before} now, 0 failed)" in done.stdout
    assert sorted(read_pandas(out)["run_index"]) == list(range(6))
