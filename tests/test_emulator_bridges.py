"""Serial bridges: in-memory (deterministic, line-rate RX spacing), pty and TCP round trips,
pacing follows the speed factor."""

from __future__ import annotations

import os
import select
import socket
import time

import pytest

from emulator.chip import iom1284p as io
from emulator.chip.mcu import Mcu
from emulator.host.bridges import BridgeError, MemoryBridge, PtyBridge, TcpBridge, run_paced


def _echo_mcu() -> tuple[Mcu, list[int]]:
    """USART0 at 58,140 baud echoing every received byte + 1."""
    m = Mcu()
    rx_times: list[int] = []

    def rx() -> int:
        rx_times.append(m.cycles)
        m.UDR0 = (m.UDR0 + 1) & 0xFF
        return 50

    m.set_vector("USART0_RX", rx)
    m.UBRR0 = 42
    m.UCSR0A = 1 << io.U2X0
    m.UCSR0B = (1 << io.RXEN0) | (1 << io.TXEN0) | (1 << io.RXCIE0)
    m.sei()
    return m, rx_times


def test_memory_bridge_host_bytes_enter_one_frame_apart_and_echo_back():
    m, rx_times = _echo_mcu()
    br = MemoryBridge(m.usart0)
    arrivals: list[int] = []
    br.host.on_byte = lambda b, c: arrivals.append(c)
    br.host.write(b"abc")
    run_paced(m, 0.01, [br], speed=None)
    assert br.host.read() == b"bcd"
    assert [b - a for a, b in zip(rx_times, rx_times[1:], strict=False)] == [3440, 3440]
    assert [b - a for a, b in zip(arrivals, arrivals[1:], strict=False)] == [3440, 3440]


def test_memory_bridge_runs_are_deterministic():
    outs = []
    for _ in range(2):
        m, _t = _echo_mcu()
        br = MemoryBridge(m.usart0)
        got: list[tuple[int, int]] = []
        br.host.on_byte = lambda b, c, got=got: got.append((b, c))
        br.host.write(bytes(range(40)))
        run_paced(m, 0.05, [br], speed=None)
        outs.append(got)
    assert outs[0] == outs[1] and len(outs[0]) == 40


def test_pty_bridge_round_trip_through_symlink(tmp_path):
    m, _t = _echo_mcu()
    link = tmp_path / "fc0"
    with PtyBridge(m.usart0, link=link) as br:
        assert os.path.realpath(link) == br.path
        fd = os.open(link, os.O_RDWR | os.O_NOCTTY)
        try:
            os.write(fd, b"xyz")
            got = b""
            for _ in range(20):
                run_paced(m, 0.005, [br], speed=None)
                if select.select([fd], [], [], 0.05)[0]:
                    got += os.read(fd, 100)
                if len(got) >= 3:
                    break
            assert got == b"yz{"
        finally:
            os.close(fd)
    assert not link.exists()


def test_pty_bridge_refuses_to_replace_a_regular_file(tmp_path):
    m = Mcu()
    f = tmp_path / "not_a_link"
    f.write_text("keep me")
    with pytest.raises(BridgeError, match="not a symlink"):
        PtyBridge(m.usart0, link=f)
    assert f.read_text() == "keep me"


def test_tcp_bridge_binds_localhost_and_round_trips():
    m, _t = _echo_mcu()
    with TcpBridge(m.usart0) as br:
        assert br.host == "127.0.0.1" and br.url.startswith("socket://127.0.0.1:")
        with socket.create_connection((br.host, br.port), timeout=2) as c:
            run_paced(m, 0.001, [br], speed=None)  # accept
            c.sendall(b"AB")
            got = b""
            for _ in range(40):
                run_paced(m, 0.002, [br], speed=None)
                if select.select([c], [], [], 0.02)[0]:
                    got += c.recv(100)
                if len(got) >= 2:
                    break
            assert got == b"BC"


def test_pacing_sleeps_to_follow_speed_factor():
    m = Mcu()
    fake = [0.0]
    slept: list[float] = []

    def sleep(dt: float) -> None:
        slept.append(dt)
        fake[0] += dt

    run_paced(m, 0.01, [], speed=2.0, clock=lambda: fake[0], sleep=sleep)
    assert fake[0] == pytest.approx(0.005)  # 10 ms emulated at 2x = 5 ms wall
    assert len(slept) == 10
    with pytest.raises(ValueError, match="speed"):
        run_paced(m, 0.01, [], speed=0.0)


def test_host_at_57600_baud_is_received_by_the_58140_baud_usart():
    m, rx_times = _echo_mcu()
    br = MemoryBridge(m.usart0, host_baud=57_600)
    br.host.write(b"hello")
    run_paced(m, 0.01, [br], speed=None)
    assert br.host.read() == b"ifmmp"
    assert m.UCSR0A & ((1 << io.FE0) | (1 << io.UPE0)) == 0
    bit = round(20_000_000 / 57_600)  # 347 cycles
    assert [b - a for a, b in zip(rx_times, rx_times[1:], strict=False)] == [10 * bit] * 4
    with pytest.raises(BridgeError, match="positive"):
        MemoryBridge(m.usart0, host_baud=0)


def _slave(br: PtyBridge) -> int:
    fd = os.open(br.path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    import tty

    tty.setraw(fd)
    return fd


def _write_all(fd: int, data: bytes) -> int:
    """Write what the pty takes without blocking; the count written."""
    n = 0
    while n < len(data):
        try:
            n += os.write(fd, data[n : n + 4096])
        except BlockingIOError:
            break
    return n


def test_pty_bridge_holds_at_most_the_link_capacity_and_counts_the_rest():
    from emulator.host.bridges import LINK_HOLD_BYTES

    assert LINK_HOLD_BYTES == 256 + 4096  # FT232R TX buffer + the host driver's page
    m, _ = _echo_mcu()
    br = PtyBridge(m.usart0)
    fd = _slave(br)
    try:
        sent = _write_all(fd, b"x" * 12_000)
        for _ in range(200):  # the pty hands over at most 4,095 bytes per read
            br.poll()
            if br.bytes_from_host + br.bytes_dropped == sent:
                break
            time.sleep(0.01)
        assert m.usart0.host_queued() == LINK_HOLD_BYTES
        assert br.bytes_from_host == LINK_HOLD_BYTES
        assert br.bytes_from_host + br.bytes_dropped == sent
        run_paced(m, 0.05, [br], speed=None)  # 0.05 s at the line rate: ~290 bytes
        assert m.usart0.host_queued() <= LINK_HOLD_BYTES
        c = br.counters()
        assert c["bytes_dropped"] == sent - LINK_HOLD_BYTES and c["rx_overruns"] == 0
    finally:
        os.close(fd)
        br.close()


def test_pty_bridge_with_overflow_block_leaves_the_excess_in_the_pty():
    m, _ = _echo_mcu()
    br = PtyBridge(m.usart0, overflow="block", capacity=100)
    fd = _slave(br)
    try:
        sent = _write_all(fd, b"y" * 1000)
        time.sleep(0.05)
        br.poll()
        assert m.usart0.host_queued() == 100 and br.bytes_dropped == 0
        run_paced(m, 1.0, [br], speed=None)  # the line drains it all, nothing lost
        assert br.bytes_from_host == sent and br.bytes_dropped == 0
    finally:
        os.close(fd)
        br.close()
    with pytest.raises(BridgeError, match="overflow"):
        PtyBridge(m.usart0, overflow="nope")


def test_pty_link_is_taken_over_and_removed_only_by_its_owner(tmp_path):
    m = Mcu()
    link = tmp_path / "fc"
    first = PtyBridge(m.usart0, link)
    second = PtyBridge(m.usart0, link)
    try:
        assert second.took_over == first.path and os.readlink(link) == second.path
        assert not first.owns_link() and second.owns_link()
        with pytest.raises(BridgeError, match="live pty"):
            PtyBridge(m.usart0, link, take_over=False)
        first.close()
        assert os.readlink(link) == second.path  # the newer emulator's link survives
    finally:
        second.close()
    assert not os.path.lexists(link)
    os.symlink("/nonexistent/pts/99", link)  # a stale link is replaced without notice
    third = PtyBridge(m.usart0, link, take_over=False)
    assert third.took_over is None
    third.close()
    assert not os.path.lexists(link)


def test_tcp_bridge_holds_at_most_its_capacity_and_counts_the_rest():
    m, _ = _echo_mcu()
    br = TcpBridge(m.usart0, capacity=500)
    c = socket.create_connection((br.host, br.port))
    try:
        br.poll()  # accept
        c.sendall(b"z" * 3000)
        for _ in range(200):
            br.poll()
            if br.bytes_from_host + br.bytes_dropped == 3000:
                break
            time.sleep(0.01)
        assert br.bytes_from_host == 500 and br.bytes_dropped == 2500
        assert m.usart0.host_queued() == 500
    finally:
        c.close()
        br.close()
