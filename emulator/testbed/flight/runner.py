"""Flying a scenario: the closed loop of rig + scripted pilot + vision computer, recorded.

Information: :func:`fly` is what ``fcemu fly`` runs. It talks to the rig only
through a :class:`Backend` (``emulator.testbed.flight.backend.RigBackend`` wraps
``emulator.testbed.rig.Rig``), so that this module imports neither ``firmware`` nor
``plant``. Everything happens on the emulator's cycle clock:

* the pilot's timeline is the R/C receiver model's stick source
  (:class:`~emulator.testbed.flight.pilot.PilotSticks`, read at every receiver frame);
* the vision computer sends a 'b' frame every ``1 / plan.rate_hz`` s of
  emulated time into USART0's receive side, and the plan's transit speeds as an 'n'
  once engaged (confirmed by the FlightCtrl's 'N'; there is no back door into the
  firmware), and the in-process ground station
  subscribes to the debug stream ('d', interval :data:`DEBUG_INTERVAL_10MS`)
  and renews the subscription every :data:`DEBUG_RENEW_S`;
* after the last sample it cancels the subscription and asks for the 32 debug
  labels (:func:`_ask_labels`), so that the capture ends with the firmware's own
  'A' answers (channel names with units) and ``fcgs replay`` names every column;
* the trajectory is sampled at :data:`SAMPLE_HZ`; every law step is traced;
* every byte the FlightCtrl transmits on USART0 is captured with its cycle.

Nothing here reads the wall clock except to report ``wall_seconds`` and to
pace a ``--pty`` run; the recorded bytes depend only on scenario and seed.
"""

from __future__ import annotations

import contextlib
import math
import os
import platform
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

import accel
from emulator.testbed.flight.pilot import PilotSticks
from emulator.testbed.flight.recording import (
    AdaptiveTraceRecorder,
    LawTraceRecorder,
    TrajectoryRecorder,
    write_raw_capture,
)
from emulator.testbed.flight.scenarios import PlantEventSpec, Scenario
from emulator.testbed.flight.summary import RunCounters, summarize
from emulator.testbed.flight.vision import VisionComputer
from firmware.law.laws import GAIN_SETS, LAW_NAMES
from protocol.framing import ADDR_FC
from protocol.messages import DEBUG_CHANNELS, GAIN_FIELDS, build_frame
from vision import computer as vcomp
from vision.camera import CameraFrame, camera_pose
from vision.mission import MissionTargets
from vision.params import CAMERA_OFFSET_BODY_M

SAMPLE_HZ = 128
"""Trajectory samples per emulated second (one per main-loop frame)."""
DEBUG_INTERVAL_10MS = 2
"""DebugOut subscription interval, units of 10 ms (50 Hz)."""
DEBUG_INTERVAL_WITH_MODEL_10MS = 10
"""DebugOut interval beside the vision computer's 'b', 'E' and 'I' (10 Hz): the
line budget of docs/protocol.md."""
VISION_MODES = ("truth", "model", "external")
"""``truth``: the in-process stand-in (truth, no noise, no delay); ``model``: the vision
computer of ``vision.computer`` (PTAM model + EKF), the same code as ``fcgs vision``;
``external``: no vision in the process: a separate ``fcgs vision`` on the pty and the
camera port sends the estimates (the scenario's waypoints and transit speeds are not
flown; the pilot's position-hold switch engages the hold)."""
DEBUG_RENEW_S = 2.0
"""Renewal period of the debug subscription, s (it lapses after 4 s)."""
LABEL_REQUEST_SPACING_S = 0.008
"""Time between the 32 debug-label requests after the flight, s: one 'A' answer is 30
bytes, 5.2 ms of line at 58,140 baud, so each has left before the next is asked for and
the firmware's answer queue (8) never fills; the epilogue lasts 32 x 8 ms + the last
answer, about 0.29 s of emulated time after ``--seconds``."""
LABEL_TAIL_S = 0.03
"""Emulated time run after the last label request, s, so that its answer has left."""
CHUNK_S = 0.25
"""Emulated time advanced between progress updates, s."""
PACED_CHUNK_S = 0.002
"""Emulated time between pty polls when paced to the wall clock, s."""
Q12 = 4096.0
"""Scale of the law's Q12 outputs (rad, rad/s)."""


class Backend(Protocol):
    """What a flight needs of the rig (``docs/flight.md``, "What the flight uses of the rig")."""

    f_cpu: int

    @property
    def cycles(self) -> int: ...

    def schedule(self, cycle: int, fn: Callable[[int], None]) -> None: ...

    def run_until(self, cycle: int) -> None: ...

    def usart0_write(self, data: bytes) -> None: ...

    def on_usart0_tx(self, fn: Callable[[int], None]) -> None: ...

    def set_stick_source(self, source: PilotSticks) -> None: ...

    def on_law_step(self, fn: Callable[[int, Any, Any, Any, Any], None]) -> None: ...

    def schedule_plant_event(self, spec: PlantEventSpec, t_abs_s: float) -> None: ...

    def truth(self) -> dict[str, tuple[float, ...]]: ...

    def fc_mode(self) -> int: ...

    def plant_crashed(self) -> bool: ...

    def counters(self) -> tuple[int, int, float]: ...


@dataclass
class FlightResult:
    """Everything a flight produced, in memory (``write`` puts it in a directory)."""

    scenario: Scenario
    seed: int
    summary: dict[str, Any]
    trajectory: dict[str, np.ndarray]
    law_trace: LawTraceRecorder
    tx_bytes: bytearray
    tx_cycles: list[int]
    f_cpu: int
    files: dict[str, Path] = field(default_factory=dict)
    vision_estimates: dict[str, np.ndarray] | None = None
    """``--vision model``: every estimate sent (``vision_estimates.npz``), else None."""
    adaptive: dict[str, np.ndarray] | None = None
    """``adaptive_trace.npz``'s arrays (``AdaptiveTraceRecorder``), None when the
    firmware gave no adaptive outputs (the baseline law)."""


class _Periodic:
    """A scheduled callback that calls ``fn(t_s)`` at ``phase_s + k * period_s`` for k = 0, 1, ...

    Each call schedules the next one on the backend's cycle clock at
    ``round((phase_s + k * period_s) * f_cpu)`` (computed from k, so there is no
    drift), until that cycle would pass ``end_cycle``. ``t_s`` is the emulated
    time of the call, s (the backend's cycle count / ``f_cpu``).
    """

    def __init__(
        self,
        backend: Backend,
        end_cycle: int,
        period_s: float,
        phase_s: float,
        fn: Callable[[float], None],
    ) -> None:
        self.b = backend
        self.f_cpu: int = backend.f_cpu
        self.end_cycle = end_cycle
        self.period_s = period_s
        self.phase_s = phase_s
        self.fn = fn
        self.k = 0
        """Index of the call that is scheduled next."""

    def start(self) -> None:
        """Schedule call k = 0, at ``phase_s``."""
        self.b.schedule(round(self.phase_s * self.f_cpu), self)

    def __call__(self, _seq: int) -> None:
        f = self.f_cpu
        self.fn(self.b.cycles / f)
        self.k += 1
        nxt = round((self.phase_s + self.k * self.period_s) * f)
        if nxt <= self.end_cycle:
            self.b.schedule(nxt, self)


class _Flight:
    """The per-run state the scheduled callbacks share."""

    def __init__(
        self,
        backend: Backend,
        scenario: Scenario,
        end_cycle: int,
        computer: vcomp.VisionComputer | None = None,
        targets: vcomp.PlanTargets | MissionTargets | None = None,
        external: bool = False,
    ) -> None:
        self.b = backend
        self.sc = scenario
        self.end_cycle = end_cycle
        self.f_cpu = backend.f_cpu
        self.traj = TrajectoryRecorder()
        self.trace = LawTraceRecorder()
        self.adaptive = AdaptiveTraceRecorder(backend.f_cpu)
        ao = getattr(backend, "adaptive_out", None)
        self._adaptive_out: Callable[[], Any] | None = ao if callable(ao) else None
        eff = getattr(backend, "rotor_effectiveness", None)
        self._effectiveness: Callable[[], Any] | None = eff if callable(eff) else None
        self.tx_bytes = bytearray()
        self.tx_cycles: list[int] = []
        self.last_out: Any = None
        self.crashed_at_s: float | None = None
        self.closed = False
        """The flight is over (:func:`_ask_labels` runs): law steps are no longer traced."""
        """Emulated time of the first sample at which the plant reported a crash, s."""
        self.rx_log: list[tuple[int, int]] = []
        """(cycle, bytes) of every write to the FlightCtrl from this process."""
        self.external = external
        """Vision from a separate process (``--vision external``)."""
        self.computer = computer
        """The vision computer (``--vision model``), fed in memory; None: the stand-in."""
        self.targets = targets
        self.camera_k = 0
        self.vision = (
            VisionComputer(scenario.vision, scenario.trial_start_s)
            if scenario.vision and computer is None and not external
            else None
        )

    # --- scheduled work ---------------------------------------------------------
    def _every(self, period_s: float, fn: Callable[[float], None], phase_s: float = 0.0) -> None:
        """Call ``fn(t_s)`` at phase + k * period (cycle-exact, no drift)."""
        _Periodic(self.b, self.end_cycle, period_s, phase_s, fn).start()

    def vision_tick(self, t_s: float) -> None:
        assert self.vision is not None
        tr = self.b.truth()
        self.b.usart0_write(self.vision.frame(t_s, tr["pos"], tr["vel"], tr["euler"]))

    def camera_tick(self, t_s: float) -> None:
        """A camera frame (``--vision model``): its true pose to the vision computer, and
        the computer's output due when the tracker's pose is released."""
        comp = self.computer
        assert comp is not None
        tr = self.b.truth()
        pos, q = camera_pose(tr["pos"], tr["euler"], CAMERA_OFFSET_BODY_M)
        t_ns = self.b.cycles * 1_000_000_000 // self.f_cpu
        comp.on_camera(CameraFrame(self.camera_k, t_ns, pos, q))
        self.camera_k += 1
        due = comp.next_release_s()
        if due is not None:
            self.b.schedule(max(self.b.cycles, round(due * self.f_cpu)), self.vision_release)

    def vision_release(self, _seq: int) -> None:
        comp = self.computer
        assert comp is not None
        if self.closed:  # a release due after the flight: the vision computer is off
            return
        data = comp.poll(self.b.cycles / self.f_cpu)
        if data:
            self.b.usart0_write(data)
            self.rx_log.append((self.b.cycles, len(data)))

    def debug_renew(self, _t_s: float) -> None:
        with_vision = self.computer is not None or self.external
        interval = DEBUG_INTERVAL_WITH_MODEL_10MS if with_vision else DEBUG_INTERVAL_10MS
        data = build_frame("d", address=ADDR_FC, interval=interval)
        self.b.usart0_write(data)
        self.rx_log.append((self.b.cycles, len(data)))

    def sample(self, t_s: float) -> None:
        tr = self.b.truth()
        if self.crashed_at_s is None and self.b.plant_crashed():
            self.crashed_at_s = t_s
        out = self.last_out
        if self.targets is not None:
            target = self.targets.target_at(t_s)
        else:
            target = self.vision.target_at(t_s) if self.vision else None
        row: dict[str, Any] = {
            "t_s": t_s,
            "pos_ned_m": tr["pos"],
            "vel_ned_m_s": tr["vel"],
            "euler_rad": tr["euler"],
            "rates_rad_s": tr["rates"],
            "rotor_rad_s": tr["rotor"],
            "target_ned_m": target,
            "fc_mode": self.b.fc_mode(),
            "rotor_effectiveness_true": (
                self._effectiveness() if self._effectiveness is not None else None
            ),
        }
        if out is not None:
            row["motor_setpoint"] = (
                out.motor1, out.motor2, out.motor3, out.motor4, out.motor5, out.motor6,
            )  # fmt: skip
            row["est_euler_rad"] = (out.phi_q12 / Q12, out.theta_q12 / Q12, out.psi_q12 / Q12)
            row["est_rates_rad_s"] = (out.p_q12 / Q12, out.q_q12 / Q12, out.r_q12 / Q12)
            row["est_alt_m"] = out.alt_mm / 1000.0
            row["est_climb_m_s"] = out.climb_mm_s / 1000.0
            row["law_mode"] = out.mode
        else:
            row["motor_setpoint"] = (0,) * 6
        self.traj.append(**row)

    def law_step(self, cycle: int, inputs: Any, state: Any, outputs: Any, state_next: Any) -> None:
        if self.closed:
            return
        self.trace.append(cycle, inputs, state, outputs, state_next)
        self.last_out = outputs
        if self._adaptive_out is not None:
            ao = self._adaptive_out()
            if ao is not None:
                self.adaptive.append(cycle, ao)

    def tx(self, byte: int) -> None:
        self.tx_bytes.append(byte)
        c = self.b.cycles
        self.tx_cycles.append(c)
        if self.computer is not None and not self.closed:
            self.computer.on_fc_bytes(bytes((byte,)), c / self.f_cpu)
        elif self.vision is not None and self.vision.needs_fc_bytes:
            self.vision.on_fc_bytes(bytes((byte,)))  # the stand-in's 'N' confirmations


def fly(
    backend: Backend,
    scenario: Scenario,
    seconds: float | None = None,
    seed: int = 0,
    progress: Callable[[float], None] | None = None,
    pace: float | None = None,
    io_poll: Callable[[], None] | None = None,
    vision: str = "truth",
    camera_rate: int = 60,
    latency_ms: float | None = None,
    vision_outages: tuple[tuple[float, float], ...] = (),
) -> FlightResult:
    """Fly ``scenario`` on ``backend`` for ``seconds`` (default: the scenario's length).

    ``progress(emulated_s)`` is called every :data:`CHUNK_S`; ``pace`` (> 0)
    holds emulated time to ``pace`` x the wall clock (1.0 = real time, for
    watching on a pty); None runs as fast as possible. ``io_poll()`` (the
    pty bridge) is called every :data:`PACED_CHUNK_S` of emulated time when
    pacing, every :data:`CHUNK_S` otherwise. ``vision`` (:data:`VISION_MODES`):
    who sends the scenario's 'b' frames; with ``model`` the camera runs at
    ``camera_rate`` Hz and the tracker's latency is ``latency_ms`` (None: the
    default of ``vision.params``), the model seeded with ``seed``;
    ``vision_outages``: forced tracking losses, s since the trial start.
    """
    if vision not in VISION_MODES:
        raise ValueError(f"vision must be one of {VISION_MODES}, got {vision!r}")
    total_s = scenario.default_seconds if seconds is None else float(seconds)
    if not (math.isfinite(total_s) and total_s > 0):
        raise ValueError(f"flight length must be a positive number of seconds, got {seconds!r}")
    f = backend.f_cpu
    end_cycle = round(total_s * f)
    computer: vcomp.VisionComputer | None = None
    targets: vcomp.PlanTargets | MissionTargets | None = None
    mission: MissionTargets | None = None
    if scenario.vision is not None and scenario.vision.mission is not None and vision == "truth":
        vision = "model"  # a mission runs on the vision computer (its 'E'-driven states)
    if vision == "model" and scenario.vision is not None and scenario.vision.mission is not None:
        mission = MissionTargets(scenario.vision.mission)
        targets = mission
    elif vision == "model" and scenario.vision is not None:
        plan = scenario.vision
        targets = vcomp.PlanTargets(
            scenario.trial_start_s,
            plan.hold_s,
            [(w.t_s, w.offset_ned_m) for w in plan.waypoints],
            send_velocity=plan.send_velocity,
            send_attitude=plan.send_attitude,
            transit_m_s=(plan.transit_xy_m_s, plan.transit_z_m_s),
        )
    if targets is not None:
        computer = vcomp.VisionComputer(
            camera_rate,
            targets,
            latency_s=None if latency_ms is None else latency_ms / 1000.0,
            seed=seed,
            log=True,
            outages=tuple(
                (scenario.trial_start_s + a, scenario.trial_start_s + b) for a, b in vision_outages
            ),
        )
    fl = _Flight(backend, scenario, end_cycle, computer, targets, external=vision == "external")
    backend.on_usart0_tx(fl.tx)
    backend.on_law_step(fl.law_step)
    t0 = scenario.trial_start_s
    for ev in scenario.events:
        backend.schedule_plant_event(ev, t0 + ev.t_s)
    if scenario.vision is not None and vision != "external":
        v = scenario.vision  # its transit speeds go over the link ('n', vision.nav)
        if computer is not None:
            fl._every(1.0 / camera_rate, fl.camera_tick)
        else:
            fl._every(1.0 / v.rate_hz, fl.vision_tick, phase_s=0.5 / v.rate_hz)
    backend.set_stick_source(PilotSticks(scenario.pilot, f))
    fl._every(DEBUG_RENEW_S, fl.debug_renew, phase_s=0.1)
    fl._every(1.0 / SAMPLE_HZ, fl.sample)

    wall0 = time.perf_counter()
    chunk = round((PACED_CHUNK_S if pace else CHUNK_S) * f)
    next_progress = 0.0
    c = backend.cycles
    while c < end_cycle:
        c = min(c + chunk, end_cycle)
        backend.run_until(c)
        if io_poll is not None:
            io_poll()
        if pace:
            ahead = c / f / pace - (time.perf_counter() - wall0)
            if ahead > 0:
                time.sleep(ahead)
        if progress is not None and c / f >= next_progress:
            progress(c / f)
            next_progress = c / f + CHUNK_S
    wall = time.perf_counter() - wall0

    plant_crashed = backend.plant_crashed()
    traj = fl.traj.arrays()
    overruns, main_max, load = backend.counters()
    counters = RunCounters(
        sim_seconds=end_cycle / f,
        wall_seconds=wall,
        overruns=overruns,
        main_loop_max_cycles=main_max,
        handler_load=load,
        extra={
            "seed": seed,
            "law_steps": len(fl.trace),
            "serial_tx_bytes": len(fl.tx_bytes),
            "vision_frames": fl.vision.frames_sent
            if fl.vision
            else (computer.counters["b_sent"] if computer else 0),
            "plant_crashed_at_s": fl.crashed_at_s,
            "crash_reason": getattr(backend, "crash_reason", lambda: "")(),
            "serial": getattr(backend, "serial_counters", dict)(),
            "strict": bool(getattr(backend, "strict", True)),
            "build": accel.status().mode,
            "build_reason": accel.status().reason,
            "python": f"{platform.python_version()} ({sys.executable})",
        },
    )
    if computer is not None:
        counters.extra.update(_model_summary(computer, traj, camera_rate, t0))
        if mission is not None:
            counters.extra.update(mission_summary(mission, traj))
        counters.extra["serial_load"] = _line_load(fl, t0, end_cycle / f)
    adaptive = fl.adaptive.arrays() if len(fl.adaptive) else None
    _ask_labels(fl, end_cycle)  # every figure above is taken: the flight is not changed
    counters.extra["serial_tx_bytes"] = len(fl.tx_bytes)
    summary = summarize(scenario, traj, counters, plant_crashed=plant_crashed, adaptive=adaptive)
    flown = getattr(backend, "controller", None)  # the rig's; a stand-in may not say
    if flown is not None:
        summary["controller"] = flown
    law = getattr(backend, "law", None)  # what the firmware flew (its settings field law)
    if isinstance(law, str):
        summary["law"] = law
        summary["gain_set"] = GAIN_SETS[LAW_NAMES.index(law)]
        gains = getattr(backend, "gain_settings", None)  # the firmware's, read back
        if isinstance(gains, dict) and gains:
            summary["gain_settings"] = dict(gains)
            pcts = sorted(set(gains.values()))
            if len(gains) == len(GAIN_FIELDS) and len(pcts) == 1:
                what = f"every gain at {pcts[0]} %"
            else:
                what = ", ".join(f"{k} {v} %" for k, v in gains.items())
            summary["gain_set"] = f"{summary['gain_set']}, {what}"
    return FlightResult(
        scenario,
        seed,
        summary,
        traj,
        fl.trace,
        fl.tx_bytes,
        fl.tx_cycles,
        f,
        adaptive=adaptive,
        vision_estimates=_estimate_arrays(computer) if computer is not None else None,
    )


def _ask_labels(fl: _Flight, end_cycle: int) -> None:
    """After the flight: cancel the debug (and IMU) subscriptions, ask for the 32 labels.

    Asked for during the flight (as ``fcgs log`` does when it starts), the requests would
    shift the firmware's main-loop timing and with it the sensor samples and their noise
    draws: a different flight (the hover's drift before position hold moved by 0.6 m when
    they were sent at boot, measured). Asked for afterwards, the flight's trajectory, law
    trace and capture up to ``end_cycle`` are exactly those of a flight without them; the
    capture ends with the firmware's 'A' answers, which ``fcgs replay`` reads wherever
    they are. Nothing is recorded but the transmitted bytes; the run lasts about
    ``32 x LABEL_REQUEST_SPACING_S + LABEL_TAIL_S`` (0.29 s) longer than ``end_cycle``.
    """
    fl.closed = True
    b = fl.b
    f = fl.f_cpu
    b.usart0_write(build_frame("d", address=ADDR_FC, interval=0))
    if fl.computer is not None:  # and the vision computer's IMU stream ('i', docs/vision.md)
        b.usart0_write(build_frame("i", address=ADDR_FC, interval=0))
    step = round(LABEL_REQUEST_SPACING_S * f)
    c = end_cycle
    for k in range(DEBUG_CHANNELS):
        c += step
        b.run_until(c)
        b.usart0_write(build_frame("a", address=ADDR_FC, index=k))
    b.run_until(c + round(LABEL_TAIL_S * f))


LINE_BYTES_PER_S = 5814.0
"""Bytes per second each way at 58,140 baud, 10 bits per byte (docs/protocol.md)."""


def _line_load(fl: _Flight, t_from_s: float, t_to_s: float) -> dict[str, float]:
    """Share of the line used each way from ``t_from_s`` to ``t_to_s`` (emulated s):
    ``to_fc`` the bytes this process wrote, ``from_fc`` the bytes the FlightCtrl sent."""
    f = fl.f_cpu
    c0, c1 = round(t_from_s * f), round(t_to_s * f)
    span = (c1 - c0) / f
    if span <= 0:
        return {"to_fc": math.nan, "from_fc": math.nan}
    rx = sum(n for c, n in fl.rx_log if c0 <= c < c1)
    tx = sum(1 for c in fl.tx_cycles if c0 <= c < c1)
    return {"to_fc": rx / span / LINE_BYTES_PER_S, "from_fc": tx / span / LINE_BYTES_PER_S}


LIFTOFF_M = 0.03
"""Truth: the cg this far above its height at rest (the first sample) is airborne, m."""


def mission_summary(mission: MissionTargets, traj: dict[str, np.ndarray]) -> dict[str, Any]:
    """What a mission adds to summary.json, from the truth (``traj``) at the landings the
    vision computer recorded (``mission.landings``):

    * ``touchdown_errors_m``: per landing, the horizontal distance of the true cg from
      the site (its map coordinates taken as true ones) when the FlightCtrl reported the
      touchdown, m;
    * ``touchdown_s``: those instants; ``contact_s``: the first truth sample after the
      land request with the cg within :data:`LIFTOFF_M` of its height at rest (the feet
      reached the ground), emulated s;
    * ``takeoff_delays_s``: per landing followed by a take-off, from that contact to the
      first truth sample after the next take-off request with the cg more than
      :data:`LIFTOFF_M` above its height at rest (lift-off), s;
    * ``landings_planned`` / ``landings``, ``mission_done``, ``mission_states`` (the state
      log), ``touchdown_error_slope_m_per_circuit`` (least-squares slope of the errors
      against the circuit number, with two or more circuits).
    """
    t = traj["t_s"]
    pos = traj["pos_ned_m"]
    out: dict[str, Any] = {
        "mission": mission.mission.name,
        "landings_planned": len(mission.mission.legs),
        "mission_done": mission.done,
        "mission_states": [(round(ts, 4), st) for ts, st in mission.log],
    }
    if not len(t):
        return out
    h = -pos[:, 2]
    airborne = h > h[0] + LIFTOFF_M
    errors: list[float] = []
    touch: list[float] = []
    contact: list[float] = []
    delays: list[float] = []
    circuits: list[int] = []
    n_sites = len(mission.mission.sites)
    for ld in mission.landings:
        if ld.touchdown_s is None:
            continue
        k = min(int(np.searchsorted(t, ld.touchdown_s)), len(t) - 1)
        errors.append(float(math.hypot(pos[k, 0] - ld.site.north_m, pos[k, 1] - ld.site.east_m)))
        touch.append(float(t[k]))
        j = int(np.searchsorted(t, ld.land_s))
        down = np.nonzero(~airborne[j : k + 1])[0]
        c = float(t[j + down[0]]) if len(down) else float(t[k])
        contact.append(c)
        circuits.append(ld.leg // n_sites)
        if ld.takeoff_cmd_s is not None:
            j = int(np.searchsorted(t, ld.takeoff_cmd_s))
            up = np.nonzero(airborne[j:])[0]
            if len(up):
                delays.append(float(t[j + up[0]]) - c)
    out.update(
        landings=len(errors),
        touchdown_errors_m=errors,
        touchdown_s=touch,
        contact_s=contact,
        takeoff_delays_s=delays,
        max_touchdown_error_m=max(errors) if errors else None,
        max_takeoff_delay_s=max(delays) if delays else None,
    )
    if len(set(circuits)) >= 2:
        out["touchdown_error_slope_m_per_circuit"] = float(np.polyfit(circuits, errors, 1)[0])
    return out


def _estimate_arrays(comp: vcomp.VisionComputer) -> dict[str, np.ndarray]:
    """The vision computer's sent estimates as arrays: ``t_s`` (the time each is valid for,
    emulated s), ``sent_s``, ``pos_ned_m`` / ``vel_ned_m_s`` / ``euler_rad`` (n, 3) of the cg,
    ``flags`` (the 'b' flags; bit 0 = position valid)."""
    e = comp.estimates
    return {
        "t_s": np.array([x.t_s for x in e], float),
        "sent_s": np.array([x.sent_s for x in e], float),
        "pos_ned_m": np.array([x.position_m for x in e], float).reshape(len(e), 3),
        "vel_ned_m_s": np.array([x.velocity_m_s for x in e], float).reshape(len(e), 3),
        "euler_rad": np.array([x.euler_rad for x in e], float).reshape(len(e), 3),
        "flags": np.array([x.flags for x in e], np.int64),
    }


def _model_summary(
    comp: vcomp.VisionComputer, traj: dict[str, np.ndarray], camera_rate: int, trial_start_s: float
) -> dict[str, Any]:
    """What ``--vision model`` adds to summary.json: the computer's settings and counters,
    the RMS of its sent estimates against the truth at the time each is valid for (m) and
    of the tracker's raw poses over the same span (m),
    and the RMS of the truth position against the target from the trial start (m)."""
    out: dict[str, Any] = {
        "vision": "model",
        "camera_rate_hz": camera_rate,
        "vision_latency_ms": round(comp.latency_s * 1000.0, 3),
        "vision_counters": dict(comp.counters),
        "vision_map_scale": comp.model.scale,
        "vision_map_yaw_deg": math.degrees(comp.model.yaw_error_rad),
    }
    t = traj["t_s"]
    est = [e for e in comp.estimates if e.flags & vcomp.FLAG_POSITION]
    if est and len(t):
        te = np.array([e.t_s for e in est])
        pe = np.array([e.position_m for e in est])
        truth = np.stack([np.interp(te, t, traj["pos_ned_m"][:, k]) for k in range(3)], axis=1)
        out["vision_estimate_rms_m"] = float(np.sqrt(((pe - truth) ** 2).sum(axis=1).mean()))
        out["vision_age_ms_mean"] = float(np.mean([(e.sent_s - e.t_s) * 1000.0 for e in est]))
        # the tracker's own poses over the same span, before the EKF
        t_lo, t_hi = float(te.min()), float(te.max())
        raw = [(t, p) for t, p in comp.raw_poses if t_lo <= t <= t_hi]
        if raw:
            tr_ = np.array([t for t, _ in raw])
            pr = np.array([p for _, p in raw])
            truth_r = np.stack(
                [np.interp(tr_, t, traj["pos_ned_m"][:, k]) for k in range(3)], axis=1
            )
            out["vision_raw_rms_m"] = float(np.sqrt(((pr - truth_r) ** 2).sum(axis=1).mean()))
    tgt = traj["target_ned_m"]
    ok = (~np.isnan(tgt).any(axis=1)) & (t >= trial_start_s) if len(t) else np.zeros(0, bool)
    if np.any(ok):
        err = traj["pos_ned_m"][ok] - tgt[ok]
        out["position_rms_to_target_m"] = float(np.sqrt((err**2).sum(axis=1).mean()))
    return out


def _atomic(path: Path, write: Callable[[Path], object]) -> None:
    """``write(tmp)`` then rename to ``path``: a failure (a full disk) leaves no temporary
    file and no half-written ``path`` (an older complete file stays as it was)."""
    tmp = path.with_name(f"{path.stem}.tmp{path.suffix}")  # the suffix names the format
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


@dataclass
class ComparedRun:
    """A recorded run drawn beside this one in ``--plot`` (``load_compared``)."""

    label: str
    controller: str
    trajectory: dict[str, np.ndarray]
    adaptive: dict[str, np.ndarray] | None
    summary: dict[str, Any] | None = None
    """Its ``summary.json`` (the figure marks its crash from it)."""


def load_compared(run_dir: Path, result: FlightResult) -> ComparedRun:
    """The run in ``run_dir`` (``summary.json`` + ``trajectory.npz``, optional
    ``adaptive_trace.npz``) to overlay on ``result``: it must be the same scenario (or
    its baseline, ``<name>-adaptive`` beside ``<name>``) and the same seed and trial start;
    ``ValueError`` with a one-line reason otherwise."""
    import json

    from emulator.testbed.flight.scenarios import baseline_of

    try:
        summ = json.loads((run_dir / "summary.json").read_text())
        with np.load(run_dir / "trajectory.npz") as z:
            traj = {k: z[k] for k in z.files}
    except (OSError, ValueError) as exc:
        raise ValueError(f"{run_dir}: not a readable fcemu fly run ({exc})") from None
    mine = baseline_of(result.scenario)
    theirs = str(summ.get("scenario", ""))
    if theirs.removesuffix("-adaptive-frozen").removesuffix("-adaptive") != mine:
        raise ValueError(f"{run_dir} flew {theirs!r}, not {result.scenario.name!r} or its baseline")
    if summ.get("seed") != result.seed:
        raise ValueError(
            f"{run_dir} was flown with seed {summ.get('seed')}, this run {result.seed}"
        )
    if summ.get("trial_start_s") != result.scenario.trial_start_s:
        raise ValueError(f"{run_dir} has another trial start ({summ.get('trial_start_s')} s)")
    adaptive = None
    ap = run_dir / "adaptive_trace.npz"
    if ap.exists():
        with np.load(ap) as z:
            adaptive = {k: z[k] for k in z.files}
    controller = str(summ.get("controller") or ("adaptive" if adaptive is not None else "baseline"))
    return ComparedRun(f"{controller} ({run_dir.name})", controller, traj, adaptive, summ)


def _write_figures(
    result: FlightResult, out_dir: Path, files: dict[str, Path], compare: list[ComparedRun]
) -> None:
    """``<scenario>.png`` (the trial), ``<scenario>-track.png`` (the ground track, runs
    with a position target only) and ``overview.png`` (reset to end); docs/flight.md,
    "Figures"."""
    from emulator.testbed.flight import plots

    sc = result.scenario
    summ = result.summary
    me = str(summ.get("controller") or sc.controller)
    label = me if not compare else f"{me} (this run)"
    runs = [(label, result.trajectory, plots.style_of(me))]
    lam = {label: result.adaptive}
    t0 = sc.trial_start_s
    crashes = {label: plots.crash_marker(summ, result.trajectory, t0)}
    for c in compare:
        runs.append((c.label, c.trajectory, plots.style_of(c.controller)))
        lam[c.label] = c.adaptive
        crashes[c.label] = plots.crash_marker(c.summary, c.trajectory, t0, run=c.label)
    title = plots.figure_title(sc, summ)
    markers = plots.scenario_markers(sc)
    event = plots.first_event_s(sc)
    law = result.law_trace.arrays() if len(result.law_trace) else None
    f = result.f_cpu
    files["figure"] = out_dir / f"{sc.name}.png"
    _atomic(
        files["figure"],
        lambda p: plots.plot_trials(
            runs, t0, title, p, event_s=event, adaptive=lam, markers=markers,
            crashes=crashes, law=law, f_cpu_hz=f,
        ),
    )  # fmt: skip
    fig = plots.ground_track_figure(runs, t0, title, event, markers, crashes)
    if fig is not None:
        files["track"] = out_dir / f"{sc.name}-track.png"
        _atomic(files["track"], lambda p: plots.save_figure(fig, p))
    mission = sc.vision.mission if sc.vision is not None else None
    if mission is not None:
        from emulator.testbed.flight.mission_plots import mission_figures

        files["mission"] = out_dir / f"{sc.name}-mission.png"
        files["estimates"] = out_dir / f"{sc.name}-estimates.png"
        mission_figures(
            result.trajectory,
            result.vision_estimates,
            summ,
            mission.sites,
            title,
            files["mission"],
            files["estimates"],
        )
    own = [m for m in [crashes[label]] if m is not None]
    files["overview"] = out_dir / "overview.png"
    _atomic(
        files["overview"],
        lambda p: plots.plot_overview(result.trajectory, title, p, markers + own, t0, law, f),
    )


def write_result(
    result: FlightResult,
    out_dir: Path,
    plot: bool = False,
    compare: list[ComparedRun] | None = None,
) -> dict[str, Path]:
    """Write summary.json, serial_tx.hxraw, trajectory.npz, law_trace.npz (and PNGs) to ``out_dir``.

    With ``plot``, the trial figure overlays the ``compare`` runs (adaptive solid,
    baseline dashed) and adds the lambda_hat panel when a run has adaptive outputs.

    Each file is written to ``<stem>.tmp<suffix>`` and renamed when complete, so an
    ``OSError`` (a full disk) leaves only whole files and no temporary; ``summary.json``
    is last.
    """
    import json

    from emulator.testbed.flight.recording import save_npz
    from emulator.testbed.flight.summary import json_ready

    out_dir.mkdir(parents=True, exist_ok=True)
    files: dict[str, Path] = {}
    files["serial"] = out_dir / "serial_tx.hxraw"
    digest: list[str] = []
    _atomic(
        files["serial"],
        lambda p: digest.append(
            write_raw_capture(p, result.tx_bytes, result.tx_cycles, result.f_cpu)
        ),
    )
    result.summary["serial_sha256"] = digest[0]
    files["trajectory"] = out_dir / "trajectory.npz"
    _atomic(files["trajectory"], lambda p: save_npz(p, result.trajectory))
    files["law_trace"] = out_dir / "law_trace.npz"
    _atomic(files["law_trace"], result.law_trace.save)
    if result.vision_estimates is not None:
        est = result.vision_estimates
        files["vision_estimates"] = out_dir / "vision_estimates.npz"
        _atomic(files["vision_estimates"], lambda p: save_npz(p, est))
    adaptive = result.adaptive
    if adaptive is not None:
        files["adaptive_trace"] = out_dir / "adaptive_trace.npz"
        _atomic(files["adaptive_trace"], lambda p: save_npz(p, adaptive))
    if plot:
        _write_figures(result, out_dir, files, compare or [])
    files["summary"] = out_dir / "summary.json"
    text = json.dumps(json_ready(result.summary), indent=2, sort_keys=True, allow_nan=False) + "\n"
    _atomic(files["summary"], lambda p: p.write_text(text))
    result.files = files
    return files
