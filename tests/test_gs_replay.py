"""`fcgs replay`: CSV, statistics, plots, damaged captures, and re-emission on a pty."""

from __future__ import annotations

import csv
import json
import random
import re
import statistics
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ground_station.capture import (
    HEADER_BYTES,
    RECORD_OVERHEAD_BYTES,
    CaptureWriter,
    Direction,
)
from ground_station.link import Link, LinkError
from protocol.framing import FrameDecoder
from protocol.messages import build_frame

FCGS = [sys.executable, "-m", "ground_station"]
LABELS = [f"chan {i}" for i in range(32)]
#: Timing bound through a real pty on a shared machine: 5 ms, about 29 byte times.
REAL_PTY_TOLERANCE_NS = 5_000_000


def _analog(n: int) -> list[int]:
    return [(n * 31 + i * 977) % 65536 - 32768 for i in range(32)]


def _make_capture(path: Path, n: int = 50, labels: bool = True, seed: int = 1) -> list[int]:
    """A capture of labels then ``n`` DebugOut frames at irregular times; returns D times (ns)."""
    rnd = random.Random(seed)
    w = CaptureWriter(path, start_unix_ns=0)
    t = 1_000_000
    if labels:
        for i, label in enumerate(LABELS):
            w.write(Direction.TX, build_frame("a", index=i), t_ns=t)
            t += 2_000_000
            w.write(Direction.RX, build_frame("A", index=i, label=label), t_ns=t)
    w.write(Direction.TX, build_frame("d", interval=2), t_ns=t)
    times = []
    for k in range(n):
        t += rnd.randint(8_000_000, 30_000_000)
        frame = build_frame("D", status=[k & 255, 0], analog=_analog(k))
        if k % 7 == 3:  # some frames arrive split over two reads
            w.write(Direction.RX, frame[:40], t_ns=t - 3_000_000)
        else:
            frame = frame if k % 7 else b"\x00\x00" + frame  # and some after line noise
        w.write(Direction.RX, frame if k % 7 != 3 else frame[40:], t_ns=t)
        times.append(t)
    w.close()
    return times


def _record_offsets(blob: bytes) -> list[tuple[int, int]]:
    """(offset, data length) of every record of an undamaged capture."""
    out = []
    pos = HEADER_BYTES
    while pos < len(blob):
        n = int.from_bytes(blob[pos + 12 : pos + 16], "little")
        out.append((pos, n))
        pos += RECORD_OVERHEAD_BYTES + n
    return out


def _csv(path: Path) -> list[list[str]]:
    with open(path, newline="") as f:
        return list(csv.reader(f))


def _replay(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([*FCGS, "replay", *args], capture_output=True, text=True, timeout=timeout)


def test_csv_has_labels_receive_times_and_every_value(tmp_path):
    cap = tmp_path / "c.hxcap"
    times = _make_capture(cap)
    res = _replay(str(cap), "--csv", str(tmp_path / "o.csv"))
    assert res.returncode == 0, res.stderr
    table = _csv(tmp_path / "o.csv")
    assert table[0] == ["t_s", *LABELS]
    assert [int(round(float(r[0]) * 1e6)) for r in table[1:]] == [t // 1000 for t in times]
    assert [[int(v) for v in r[1:]] for r in table[1:]] == [_analog(k) for k in range(50)]


def test_stats_count_frames_by_command_and_find_the_gap(tmp_path):
    cap = tmp_path / "c.hxcap"
    w = CaptureWriter(cap, start_unix_ns=0)
    t = 0
    for k in range(30):
        t += 100_000_000 if k != 20 else 600_000_000  # a 0.6 s hole after frame 19
        w.write(Direction.RX, build_frame("D", status=[0, 0], analog=_analog(k)), t_ns=t)
    w.write(Direction.RX, b"#aDbad==\r", t_ns=t + 1)  # a frame with a bad checksum
    w.write(Direction.TX, build_frame("d", interval=10), t_ns=t + 2)
    w.close()
    res = _replay(str(cap), "--stats", "--json")
    assert res.returncode == 0, res.stderr
    s = json.loads(res.stdout)
    assert s["frames_by_command"] == {"D": 30}
    assert s["requests_by_command"] == {"d": 1}
    assert s["counters"]["checksum_errors"] + s["counters"]["malformed"] == 1
    assert s["gaps"] == [{"after_t_s": 2.0, "length_s": 0.6}]
    assert s["effective_rate_hz"] == pytest.approx(29 / 3.4)
    text = _replay(str(cap)).stdout  # statistics are the default
    assert "frames received by command: D 30" in text
    assert "gaps (> 150.00 ms between DebugOut frames): 1" in text


def test_plot_writes_a_png_of_the_chosen_channels(tmp_path):
    cap = tmp_path / "c.hxcap"
    _make_capture(cap)
    png = tmp_path / "p.png"
    res = _replay(str(cap), "--plot", str(png), "--channels", "chan 3", "5")
    assert res.returncode == 0, res.stderr
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    bad = _replay(str(cap), "--plot", str(png), "--channels", "nope")
    assert bad.returncode == 1 and "unknown channel 'nope'" in bad.stderr
    assert "Traceback" not in bad.stderr


def _emulator_capture(path: Path, labels: bool) -> None:
    """An ``fcemu fly`` serial_tx.hxraw: DebugOut frames, then (optionally) the 'A' labels
    at the end as the runner asks for them after the flight; cycles at 20 MHz."""
    import struct

    data = bytearray()
    cycles: list[int] = []
    c = 20_000_000
    frames = [build_frame("D", status=[0, 0], analog=_analog(k)) for k in range(10)]
    if labels:
        frames += [build_frame("A", index=i, label=lb) for i, lb in enumerate(LABELS)]
    for f in frames:
        for byte in f:
            data.append(byte)
            cycles.append(c)
            c += 3440
        c += 200_000
    head = struct.pack("<8sII", b"HXRAWTX1", 20_000_000, len(data))
    path.write_bytes(head + bytes(data) + struct.pack(f"<{len(cycles)}Q", *cycles))


def test_replay_plot_names_channels_by_label_and_says_which_clock_the_time_axis_is(tmp_path):
    import matplotlib.pyplot as plt

    from ground_station.capture import read_capture
    from ground_station.commands.replay import replay_figure
    from ground_station.debugstream import DebugTable

    emu = tmp_path / "serial_tx.hxraw"
    _emulator_capture(emu, labels=True)
    contents = read_capture(emu)
    table, _ = DebugTable.from_capture(contents)
    fig = replay_figure(table, ["chan 3", "5"], None, contents.time_basis)
    assert [ax.get_ylabel() for ax in fig.axes] == ["chan 3", "chan 5"]
    assert "emulated FlightCtrl times" in fig.axes[-1].get_xlabel()
    assert fig.axes[0].get_title(loc="left") == ""
    plt.close(fig)
    bare = tmp_path / "bare.hxraw"
    _emulator_capture(bare, labels=False)
    contents = read_capture(bare)
    table, _ = DebugTable.from_capture(contents)
    fig = replay_figure(table, None, None, contents.time_basis)
    assert fig.axes[0].get_ylabel() == "analog0"
    assert "no debug labels" in fig.axes[0].get_title(loc="left")
    plt.close(fig)
    cap = tmp_path / "c.hxcap"
    _make_capture(cap)
    contents = read_capture(cap)
    table, _ = DebugTable.from_capture(contents)
    fig = replay_figure(table, None, None, contents.time_basis)
    assert "receive times" in fig.axes[-1].get_xlabel()
    plt.close(fig)


def test_truncated_capture_replays_every_complete_row_and_says_what_was_cut(tmp_path):
    cap = tmp_path / "c.hxcap"
    _make_capture(cap)
    full = _replay(str(cap), "--csv", str(tmp_path / "full.csv"))
    assert full.returncode == 0
    blob = cap.read_bytes()
    cut = tmp_path / "cut.hxcap"
    cut.write_bytes(blob[:-30])  # kill -9 in the middle of the last record
    res = _replay(str(cut), "--csv", str(tmp_path / "cut.csv"))
    assert res.returncode == 0, res.stderr
    assert _csv(tmp_path / "cut.csv") == _csv(tmp_path / "full.csv")[:-1]
    last_record = _record_offsets(blob)[-1][0]
    assert f"skipped {len(blob) - 30 - last_record} bytes at offset {last_record}" in res.stderr
    assert "record cut off at end of file" in res.stderr


def test_bit_flipped_capture_loses_only_the_damaged_record(tmp_path):
    cap = tmp_path / "c.hxcap"
    _make_capture(cap)
    _replay(str(cap), "--csv", str(tmp_path / "full.csv"))
    blob = bytearray(cap.read_bytes())
    lengths = _record_offsets(bytes(blob))
    d_records = [p for p, n in lengths[65:] if n >= 90]  # after 64 label records and 'd'
    target = d_records[10]
    blob[target + 30] ^= 0x04
    bad = tmp_path / "bad.hxcap"
    bad.write_bytes(bytes(blob))
    res = _replay(str(bad), "--csv", str(tmp_path / "bad.csv"))
    assert res.returncode == 0, res.stderr
    rows = _csv(tmp_path / "bad.csv")
    full = _csv(tmp_path / "full.csv")
    assert len(rows) == len(full) - 1
    assert f"at offset {target}: record CRC mismatch" in res.stderr
    assert "Traceback" not in res.stderr


def test_raw_byte_file_replays_with_analog_names_and_line_times(tmp_path):
    raw = tmp_path / "serial.bin"
    frames = [build_frame("D", status=[0, 0], analog=_analog(k)) for k in range(5)]
    raw.write_bytes(b"".join(frames))
    res = _replay(str(raw), "--csv", str(tmp_path / "o.csv"), "--stats")
    assert res.returncode == 0, res.stderr
    table = _csv(tmp_path / "o.csv")
    assert table[0] == ["t_s"] + [f"analog{i}" for i in range(32)]
    assert float(table[2][0]) - float(table[1][0]) == pytest.approx(len(frames[0]) / 5760, abs=1e-6)
    assert "nominal line times (raw byte file)" in res.stdout


def test_missing_capture_is_one_clear_line(tmp_path):
    res = _replay(str(tmp_path / "none.hxcap"))
    assert res.returncode == 1
    assert res.stderr.startswith("fcgs replay: error: cannot read")


def _consume(path: str, count: int, timeout_s: float = 20) -> list:
    got = []
    with Link(path, reconnect=False, status=lambda s: None) as link:
        end = time.monotonic() + timeout_s
        while len(got) < count and time.monotonic() < end:
            got.extend(link.poll())
    return got


def _start_to_pty(*args: str) -> tuple[subprocess.Popen, str]:
    proc = subprocess.Popen(
        [*FCGS, "replay", *args, "--to-pty"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    first = proc.stdout.readline()
    assert first.startswith("serial: "), first
    return proc, first.split(" ", 1)[1].strip()


def test_to_pty_re_emits_the_same_frames_in_order_with_the_recorded_timing(tmp_path):
    cap = tmp_path / "c.hxcap"
    times = _make_capture(cap, n=80, labels=False)
    proc, path = _start_to_pty(str(cap))
    got = _consume(path, 80)
    _out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    expected = [FrameDecoder().feed(build_frame("D", status=[k, 0], analog=_analog(k)))[0]
                for k in range(80)]  # fmt: skip
    assert [r.frame for r in got] == expected
    # Arrival time minus recorded time, less the constant start-up offset, per frame.
    # The emitter's own schedule is held to one byte time deterministically in
    # tests/test_gs_reemit.py; here, through a real pty and a consumer process on a
    # shared machine, the scheduler adds noise (measured: median 50-110 us when quiet,
    # over 1 ms under heavy load), so the bound is REAL_PTY_TOLERANCE_NS. A wrong
    # offset, speed or ordering would miss it by the 8-30 ms frame intervals.
    delta = [r.t_ns - t for r, t in zip(got, times, strict=True)]
    offset = statistics.median(delta)
    err_ns = [abs(d - offset) for d in delta]
    worst = max(err_ns) / 1e3
    med = statistics.median(err_ns) / 1e3
    assert statistics.median(err_ns) <= REAL_PTY_TOLERANCE_NS, f"median {med:.0f} us"
    early = statistics.median(d - offset for d in delta[:20])
    late = statistics.median(d - offset for d in delta[-20:])
    assert abs(late - early) <= REAL_PTY_TOLERANCE_NS, f"drift {(late - early) / 1e3:.0f} us"
    print(f"\nto-pty timing: median error {med:.0f} us, worst {worst:.0f} us")
    assert re.search(r"done: (\d+) of \1 records", err), err


def test_to_pty_speed_scales_the_recorded_timing(tmp_path):
    cap = tmp_path / "c.hxcap"
    times = _make_capture(cap, n=40, labels=False)
    proc, path = _start_to_pty(str(cap), "--speed", "4")
    got = _consume(path, 40)
    proc.communicate(timeout=30)
    assert len(got) == 40
    span = got[-1].t_ns - got[0].t_ns
    assert span == pytest.approx((times[-1] - times[0]) / 4, abs=2 * REAL_PTY_TOLERANCE_NS)


def test_to_pty_publishes_a_stable_link_and_removes_it(tmp_path):
    cap = tmp_path / "c.hxcap"
    _make_capture(cap, n=3, labels=False)
    link = tmp_path / "fc-replay"
    proc, path = _start_to_pty(str(cap), "--link", str(link))
    assert path == str(link) and link.is_symlink()
    assert len(_consume(str(link), 3)) == 3
    proc.communicate(timeout=30)
    assert not link.exists() and not link.is_symlink()


def test_to_pty_refuses_to_replace_a_real_file_with_its_link(tmp_path):
    cap = tmp_path / "c.hxcap"
    _make_capture(cap, n=1, labels=False)
    keep = tmp_path / "precious.txt"
    keep.write_text("mine")
    res = _replay(str(cap), "--to-pty", "--link", str(keep))
    assert res.returncode == 1 and "not a symlink" in res.stderr
    assert keep.read_text() == "mine"


def test_to_pty_gives_up_when_no_client_comes(tmp_path):
    cap = tmp_path / "c.hxcap"
    _make_capture(cap, n=1, labels=False)
    res = _replay(str(cap), "--to-pty", "--wait", "0.2")
    assert res.returncode == 1
    assert res.stdout.startswith("serial: ")
    assert "no client opened" in res.stderr


@pytest.mark.parametrize(
    "content",
    [b"", b"hello, this is a text file\n" * 40, bytes(range(256)) * 4],
    ids=["empty", "text", "binary"],
)
def test_a_file_that_is_neither_a_capture_nor_serial_frames_is_refused(tmp_path, content):
    bad = tmp_path / "notes.txt"
    bad.write_bytes(content)
    res = _replay(str(bad), "--stats")
    assert res.returncode == 1
    assert res.stderr.strip().count("\n") == 0, res.stderr
    assert res.stderr.startswith(f"fcgs replay: error: {bad} is not a capture"), res.stderr


def test_fcgs_log_against_a_replay_logs_rows_under_the_capture_labels(tmp_path):
    cap = tmp_path / "c.hxcap"
    _make_capture(cap, n=150, labels=True)  # 150 DebugOut over ~3 s
    proc, path = _start_to_pty(str(cap))
    out = tmp_path / "log.csv"
    try:
        res = subprocess.run(
            [*FCGS, "log", path, "--seconds", "2", "--out", str(out), "--quiet"],
            capture_output=True,
            text=True,
            timeout=60,
        )
    finally:
        _o, err = proc.communicate(timeout=30)
    assert res.returncode == 0, res.stderr
    table = _csv(out)
    assert table[0] == ["t_s", *LABELS]
    assert len(table) > 20  # rows, not only the header
    analog = {tuple(_analog(k)) for k in range(150)}
    assert all(tuple(int(v) for v in row[1:]) in analog for row in table[1:])
    assert re.search(r"(3[2-9]|[4-9]\d|\d{3,}) requests answered, 0 without", err), err


def test_replay_leaves_requests_it_has_no_answer_for_unanswered(tmp_path):
    cap = tmp_path / "c.hxcap"
    _make_capture(cap, n=100, labels=False)
    proc, path = _start_to_pty(str(cap))
    try:
        with (
            Link(path, reconnect=False, status=lambda s: None) as link,
            pytest.raises(LinkError, match="no 'V' answer"),
        ):
            link.request("v", b"", "V", timeout_s=0.2, attempts=1)
    finally:
        _o, err = proc.communicate(timeout=30)
    assert "0 requests answered, 1 without an answer" in err, err
