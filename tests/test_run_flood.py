"""A writer 10x faster than the line must not make ``fcemu run --pty`` deaf or fat.

The host floods the pty with valid 'a' (label) requests at 10x the line rate
for 10 s, reading what comes back. The emulator runs at ``--speed 0.5`` (the
interpreted build manages about 1.8x real time on the ground, so it keeps pace
on a loaded 2-core CI machine); "line rate" is the emulated one, 5,814 B/s of
emulated time (2,907 B/s of wall time), and so is the flood's. Bounds, stated
and generous:

* memory: the emulator's VmRSS grows by less than 50 MB during the flood
  (before the bound, an 8 MB burst took it from 44 MB to 600 MB);
* latency: version requests sent every 20 ms from the end of the flood are
  answered within 1 s of emulated time (the link holds at most 4,352 bytes, 0.75 s at the line
  rate); measured on the wall clock and scaled by the emulated / wall ratio of
  the run (<= the speed: a machine that falls behind does not fail it);
* accounting: every byte written is either delivered to the USART or counted
  as dropped, and every request the firmware acted on was answered or
  counted as unanswered (the numbers come from ``fcemu run``'s exit line);
* ``fcgs version`` then answers, and the debug stream's error channel (30)
  has counted the unanswered requests.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import threading
import time

import pytest
import serial

from protocol.framing import FrameDecoder
from protocol.messages import build_frame, parse_frame

pytestmark = pytest.mark.slow

LINE_RATE_B_S = 58_140 / 10
FLOOD_FACTOR = 10
SPEED = 0.5
FLOOD_S = 10.0
RSS_GROWTH_MAX_KB = 50 * 1024
ANSWER_WITHIN_S = 1.0

EXIT_LINE = re.compile(
    r"emulated; .* (?P<serr>\d+) serial errors; link: (?P<inb>\d+) bytes in, "
    r"(?P<drop>\d+) dropped \(link buffer full\), (?P<dor>\d+) lost to overrun \(DOR\), "
    r"(?P<out>\d+) bytes out, (?P<unread>\d+) unread; (?P<acted>\d+) requests acted on, "
    r"(?P<unans>\d+) unanswered"
)


def _rss_kb(pid: int) -> int:
    with open(f"/proc/{pid}/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    raise AssertionError("no VmRSS")


class Reader(threading.Thread):
    """Reads and decodes everything the emulator sends, counting answers by command."""

    def __init__(self, port: serial.Serial) -> None:
        super().__init__(daemon=True)
        self.port = port
        self.dec = FrameDecoder()
        self.counts: dict[str, int] = {}
        self.last_byte_at = time.monotonic()
        self.version_at: float | None = None
        self.debug_errors: list[int] = []
        self.stop = False
        self.lock = threading.Lock()

    def run(self) -> None:
        while not self.stop:
            try:
                data = self.port.read(4096)
            except (serial.SerialException, OSError):
                return
            if not data:
                continue
            now = time.monotonic()
            with self.lock:
                self.last_byte_at = now
                for f in self.dec.feed(data):
                    m = parse_frame(f)
                    self.counts[m.command] = self.counts.get(m.command, 0) + 1
                    if m.command == "V" and self.version_at is None:
                        self.version_at = now
                    if m.command == "D":
                        self.debug_errors.append(m.analog[30])


def test_a_10x_flood_is_bounded_counted_and_leaves_the_board_responsive(tmp_path):
    link = tmp_path / "fc"
    proc = subprocess.Popen(
        [sys.executable, "-m", "emulator", "run", "--pty", "--link", str(link)]
        + ["--speed", str(SPEED), "--seconds", "60"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        first = proc.stdout.readline()
        assert first.startswith("serial: "), first
        wall0 = time.monotonic()
        port = serial.Serial(str(link), 57600, timeout=0.02)
        reader = Reader(port)
        reader.start()
        time.sleep(1.0)  # boot; the firmware answers 'a' from its first main loop
        rss0 = _rss_kb(proc.pid)
        rss_max = rss0
        frames = b"".join(build_frame("a", {"index": k % 32}, address=1) for k in range(64))
        rate = LINE_RATE_B_S * FLOOD_FACTOR * SPEED  # wall-clock bytes per second
        written = 0
        t0 = time.monotonic()
        next_rss = t0
        while (now := time.monotonic()) - t0 < FLOOD_S:
            due = int((now - t0) * rate) - written
            while due > 0:
                n = port.write(frames[: min(due, len(frames))])
                written += n
                due -= n
            if now >= next_rss:
                rss_max = max(rss_max, _rss_kb(proc.pid))
                next_rss = now + 0.2
            time.sleep(0.005)
        flood_end = time.monotonic()
        assert written >= 0.95 * FLOOD_S * rate  # the writer was not held back
        # ask for the version every 20 ms, as a client retrying would: a request that
        # meets the firmware's full answer queue is dropped (and counted)
        vreq = build_frame("v", address=1)
        deadline = flood_end + 30
        next_v = flood_end
        while reader.version_at is None and (now := time.monotonic()) < deadline:
            if now >= next_v:
                port.write(vreq)
                written += len(vreq)
                next_v = now + 0.02
            time.sleep(0.005)
        assert reader.version_at is not None, "no 'V' after the flood"
        latency_wall = reader.version_at - flood_end
        rss_max = max(rss_max, _rss_kb(proc.pid))
        # ask for one debug frame, then wait for the line to go quiet (all answers read)
        port.write(build_frame("d", {"interval": 1}, address=1))
        written += len(build_frame("d", {"interval": 1}, address=1))
        time.sleep(0.5)
        port.write(build_frame("d", {"interval": 0}, address=1))
        written += len(build_frame("d", {"interval": 0}, address=1))
        while time.monotonic() - reader.last_byte_at < 1.0:
            time.sleep(0.05)
        reader.stop = True
        reader.join(5)
        port.close()
        gs = subprocess.run(
            [sys.executable, "-m", "ground_station", "version", str(link), "--timeout", "2"],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert gs.returncode == 0 and "FlightCtrl software" in gs.stdout, gs.stderr
        wall = time.monotonic() - wall0
        proc.send_signal(2)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0 and "Traceback" not in err, err
    m = EXIT_LINE.search(err)
    assert m, err
    c = {k: int(v) for k, v in m.groupdict().items()}
    emulated = float(re.search(r"after ([\d.]+) s emulated", err).group(1))
    keep_up = min(SPEED, emulated / wall)  # emulated s per wall s (<= SPEED: paced)
    print(
        f"flood: wrote {written} B in {FLOOD_S} s; {c['inb']} in, {c['drop']} dropped,"
        f" {c['dor']} DOR; RSS {rss0} -> max {rss_max} kB; 'V' {latency_wall:.3f} s after the"
        f" flood (emulator at {keep_up:.2f}x real time, so {latency_wall * keep_up:.3f} s emulated); {c['acted']} requests acted on,"
        f" {c['unans']} unanswered; answers read {reader.counts}"
    )
    assert rss_max - rss0 < RSS_GROWTH_MAX_KB
    assert latency_wall * keep_up < ANSWER_WITHIN_S
    # every byte written (ours, then fcgs's one 'v' request) was delivered or counted dropped
    fcgs_bytes = c["inb"] + c["drop"] - written
    assert 0 <= fcgs_bytes <= 3 * len(vreq)
    assert c["drop"] > 0.8 * (FLOOD_FACTOR - 1) / FLOOD_FACTOR * written  # ~90% cannot fit
    # every request acted on was answered (we read every answer) or counted unanswered;
    # fcgs's request(s) were acted on and answered to fcgs
    answered = sum(v for k, v in reader.counts.items() if k in "AVD") - reader.counts.get("D", 0)
    fcgs_requests = c["acted"] - c["unans"] - answered - 2  # our two 'd' have no answer frame
    assert 1 <= fcgs_requests <= 3
    assert c["unans"] > 0 and c["unread"] == 0
    # the debug stream's error channel carries the drops the firmware saw
    assert reader.debug_errors and reader.debug_errors[-1] >= min(c["unans"], 32767)
    assert c["serr"] >= c["unans"]
    assert not os.path.lexists(link)
