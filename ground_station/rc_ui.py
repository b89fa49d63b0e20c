"""The keyboard transmitter of ``fcgs rc --keyboard``: a curses screen of the sticks.

Information
-----------
A terminal reports key presses, not releases, so the sticks stay where the keys put
them (a throttle stick that holds its position, and roll, pitch and yaw sticks that
centre only on ``c``). Steps: throttle 5 %, the others 10 % per press. ``m`` and ``n``
play the arm and disarm stick commands (throttle bottom, yaw full left / right for
1.5 s, then back to where the sticks were); ``x`` switches the transmitter off (no
frames: the FlightCtrl sees the R/C link lost) and on again. The screen is redrawn
20 times a second and frames go out every 14 ms (``Transmitter``).
"""

from __future__ import annotations

import curses
import time
from dataclasses import replace
from typing import TYPE_CHECKING, Any

from ground_station.commands.rc import STICK_STEP, THROTTLE_STEP, Gestures
from ground_station.sticks import Sticks

if TYPE_CHECKING:
    from ground_station.commands.rc import Transmitter

REDRAW_S = 0.05
BAR = 41
"""Characters of a stick's bar (odd: the centre has its own cell)."""


def apply_key(sticks: Sticks, key: int | str, gestures: Gestures) -> tuple[Sticks, bool]:
    """The sticks after one key (curses key code or character); second: quit."""
    k = key if isinstance(key, str) else (chr(key) if 0 <= key < 256 else key)
    s = sticks
    if k == "q":
        return s, True
    if k == "w":
        s = replace(s, throttle=s.throttle + THROTTLE_STEP)
    elif k == "s":
        s = replace(s, throttle=s.throttle - THROTTLE_STEP)
    elif k == "a":
        s = replace(s, yaw=s.yaw - STICK_STEP)
    elif k == "d":
        s = replace(s, yaw=s.yaw + STICK_STEP)
    elif k == curses.KEY_UP:
        s = replace(s, pitch=s.pitch + STICK_STEP)
    elif k == curses.KEY_DOWN:
        s = replace(s, pitch=s.pitch - STICK_STEP)
    elif k == curses.KEY_LEFT:
        s = replace(s, roll=s.roll - STICK_STEP)
    elif k == curses.KEY_RIGHT:
        s = replace(s, roll=s.roll + STICK_STEP)
    elif k == "c":
        s = replace(s, roll=0.0, pitch=0.0, yaw=0.0)
    elif k == "1":
        s = replace(s, alt_hold=not s.alt_hold)
    elif k == "2":
        s = replace(s, pos_hold=not s.pos_hold)
    elif k == "x":
        s = replace(s, lost=not s.lost)
    elif k == "m":
        gestures.start("arm")
    elif k == "n":
        gestures.start("disarm")
    return s.clipped(), False


def bar(value: float, lo: float) -> str:
    """A text bar of ``value`` on lo..100: '|' at the centre (or left end), '#' filled."""
    cells = [" "] * BAR
    mid = 0 if lo == 0 else BAR // 2
    pos = round((value - lo) / (100 - lo) * (BAR - 1))
    a, b = sorted((mid, pos))
    for i in range(a, b + 1):
        cells[i] = "#"
    cells[mid] = "|"
    return "[" + "".join(cells) + "]"


def screen_lines(url: str, sent: Sticks, frames: int, gestures: Gestures) -> list[str]:
    """The screen's text (what the test reads back through tmux)."""
    g = f"{gestures.kind} {gestures.left_s():.1f} s" if gestures.kind else "-"
    return [
        f"fcgs rc  {url}",
        f"transmitter {'OFF (link lost)' if sent.lost else 'on'}   S.Bus frames sent {frames}",
        "",
        f"throttle {bar(sent.throttle, 0)} {sent.throttle:4.0f} %   w/s",
        f"yaw      {bar(sent.yaw, -100)} {sent.yaw:+4.0f} %   a/d",
        f"pitch    {bar(sent.pitch, -100)} {sent.pitch:+4.0f} %   up/down",
        f"roll     {bar(sent.roll, -100)} {sent.roll:+4.0f} %   left/right",
        "",
        f"alt hold {'ON ' if sent.alt_hold else 'off'} (1)   pos hold {'ON ' if sent.pos_hold else 'off'} (2)",
        f"gesture  {g}   (m arm, n disarm: throttle bottom, yaw full left/right, 1.5 s)",
        "",
        "c centre sticks   x transmitter off/on   q quit",
    ]


def run_keyboard(tx: Transmitter) -> None:
    """Run the UI until ``q`` (or Ctrl-C)."""
    curses.wrapper(lambda scr: _loop(scr, tx))


def _loop(scr: Any, tx: Transmitter) -> None:
    curses.curs_set(0)
    scr.nodelay(True)
    scr.keypad(True)
    sticks = Sticks()
    gestures = Gestures()
    next_draw = 0.0
    while True:
        while True:
            key = scr.getch()
            if key == -1:
                break
            sticks, quit_ = apply_key(sticks, key, gestures)
            if quit_:
                return
        sent = gestures.apply(sticks)
        if tx.due() <= 0:
            tx.send(sent)
        now = time.monotonic()
        if now >= next_draw:
            next_draw = now + REDRAW_S
            scr.erase()
            h, w = scr.getmaxyx()
            for y, line in enumerate(screen_lines(tx.url, sent, tx.frames, gestures)[:h]):
                scr.addnstr(y, 0, line, max(0, w - 1))
            scr.refresh()
        time.sleep(max(0.0, min(tx.due(), 0.005)))
