"""The flight runner's view of the rig: :class:`RigBackend` wraps ``emulator.testbed.rig.Rig``.

Information: this module is the composition-root side of ``emulator.testbed.flight``
(it imports ``emulator.testbed.rig`` and ``plant.events``); everything else in the
package sees only the ``runner.Backend`` protocol. It maps

* the scenario's :class:`~emulator.testbed.flight.scenarios.PlantEventSpec` onto
  ``plant.events`` (disturbances held to the end of the flight);
* the pilot timeline onto the rig's receiver (``Rig.set_rc_channels`` every
  :data:`RC_UPDATE_S`);
* the firmware's law hook, USART0 both ways, truth and counters onto the rig's
  methods (the transit speeds go over USART0 as 'n', docs/protocol.md).

Strict mode: the rig dispatches every interrupt individually (it has no
batched fast mode yet); ``strict=True`` demands it, ``None`` takes the rig's
default; ``sensor_noise`` is passed on when the rig accepts it.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

from emulator.host.bridges import PtyBridge
from emulator.testbed import rig as rig_mod
from emulator.testbed.camera import CameraPort, CameraPortError
from emulator.testbed.flight.pilot import PilotSticks
from emulator.testbed.flight.scenarios import PlantEventSpec, Scenario
from firmware import eeprom as fw_eeprom
from firmware import main as fw_main
from firmware.law.laws import LAW_NAMES
from plant import events as pev
from plant.params import HEXA_XL, HexacopterParams
from protocol.messages import GAIN_FIELDS, GAIN_PCT_DEFAULT

_AXES = {"x": 0, "y": 1, "z": 2}
RC_UPDATE_S = 0.002
"""How often the pilot's sticks are handed to the rig's receiver model, s (its frames
come every 14 ms (S.Bus), so a frame's sticks are at most 2 ms old)."""


CONTROLLER_FACTORY = {
    "baseline": fw_eeprom.CONTROLLER_BASELINE,
    "adaptive": fw_eeprom.CONTROLLER_ADAPTIVE,
    "adaptive-frozen": fw_eeprom.CONTROLLER_ADAPTIVE_FROZEN,
}
"""Controller name -> the firmware build option ``BuildOptions.adaptive_factory`` (the
factory settings of a blank EEPROM; the emulated board boots with a blank one)."""


def plant_event(spec: PlantEventSpec, t_abs_s: float) -> pev.Event:
    """The ``plant.events`` object of ``spec`` at emulated ``t_abs_s`` (s since reset)."""
    if spec.kind == "propeller_effectiveness":
        return pev.RotorEffectiveness(t_abs_s, spec.propeller, spec.effectiveness)
    if spec.kind == "arm_drop":
        return pev.ArmDrop(t_abs_s, spec.propeller)
    vec = [0.0, 0.0, 0.0]
    if spec.axis not in _AXES:
        raise ValueError(f"event axis must be x, y or z, got {spec.axis!r}")
    if spec.kind == "body_acceleration":
        vec[_AXES[spec.axis]] = spec.accel_m_s2
        return pev.BodyAcceleration(t_abs_s, math.inf, (vec[0], vec[1], vec[2]))
    if spec.kind == "angular_acceleration":
        vec[_AXES[spec.axis]] = spec.accel_rad_s2
        return pev.AngularAcceleration(t_abs_s, math.inf, (vec[0], vec[1], vec[2]))
    raise ValueError(f"unknown plant event kind {spec.kind!r}")


def plant_params(scenario: Scenario, base: HexacopterParams = HEXA_XL) -> HexacopterParams:
    """The plant's parameters for ``scenario``'s plant configuration: ``base`` with its
    reversible rotor (NOT THE HARDWARE) when the scenario names one, and its pack's
    charge at power-on (``Scenario.battery_soc``). (An arm drop is an
    event, not a parameter: the plant derives the new body when it happens.)"""
    if scenario.battery_soc != 1.0:
        base = dataclasses.replace(base, battery_initial_soc=scenario.battery_soc)
    if scenario.reversible_rotor:
        return dataclasses.replace(base, reversible_rotor=scenario.reversible_rotor)
    return base


class RigBackend:
    """A :class:`emulator.testbed.rig.Rig` as a flight ``Backend`` (optionally with USART0 on a pty)."""

    def __init__(
        self,
        seed: int = 0,
        sensor_noise: bool = True,
        strict: bool | None = None,
        pty: bool = False,
        camera_port: int | None = None,
        camera_rate: int = 60,
        controller: str = "baseline",
        law: str = "hexamac",
        **rig_kwargs: Any,
    ) -> None:
        if strict is not None:  # None: the rig's default (its fastest exact mode)
            rig_kwargs["strict"] = strict
        if controller not in CONTROLLER_FACTORY:
            raise ValueError(
                f"controller must be one of {', '.join(CONTROLLER_FACTORY)}, got {controller!r}"
            )
        if law not in LAW_NAMES:
            raise ValueError(f"law must be one of {', '.join(LAW_NAMES)}, got {law!r}")
        self.controller = controller
        """The controller the firmware was built for (its factory adaptive settings)."""
        # a plant with a reversible rotor (NOT THE HARDWARE) gets an adaptive firmware built
        # for it (BuildOptions.reversible_rotor: the law may mix it signed and send it the
        # direction marker); the baseline never does, so its build stays the hardware's
        # and its flight is byte for byte the hardware configuration's
        params = rig_kwargs.get("params")
        reversible = int(getattr(params, "reversible_rotor", 0) or 0)
        if controller == "baseline":
            reversible = 0
        if controller != "baseline" or law != "hexamac" or reversible:
            if rig_kwargs.get("options") is not None:
                raise ValueError("give either controller / law or options, not both")
            rig_kwargs["options"] = fw_main.BuildOptions(
                adaptive_factory=CONTROLLER_FACTORY[controller],
                law_factory=LAW_NAMES.index(law),
                reversible_rotor=reversible,
            )
        self.rig = rig_mod.Rig(seed=seed, sensor_noise=sensor_noise, **rig_kwargs)
        self.strict = bool(self.rig.strict)
        """Whether every interrupt is dispatched individually (the rig's only mode so far)."""
        self.f_cpu = rig_mod.F_CPU
        self._law_fns: list[Callable[..., None]] = []
        self.rig.on_law_step = self._law
        self.bridge: Any = PtyBridge(self.rig.mcu.usart0) if pty else None
        self.camera: CameraPort | None = None
        """The camera port of the emulated world (``--camera-port``), or None."""
        if camera_port is not None:
            plant = self.rig.plant

            def truth() -> tuple[tuple[float, ...], tuple[float, ...]]:
                tr = plant.truth
                return tr.position_m, tr.euler_rad

            mcu = self.rig.mcu
            try:
                self.camera = CameraPort(
                    mcu.schedule,
                    lambda: mcu.cycles,
                    self.f_cpu,
                    truth,
                    camera_rate,
                    port=camera_port,
                )
            except CameraPortError as exc:
                if self.bridge is not None:
                    self.bridge.close()
                raise ValueError(str(exc)) from None
            self.camera.start()

    @property
    def law(self) -> str:
        """The control law the firmware flies now (its settings field ``law``)."""
        return LAW_NAMES[self.rig.fw.law_id]

    @property
    def gain_settings(self) -> dict[str, int]:
        """The firmware's gain settings (``gain_*_pct``) that are not 100 %: the law flies
        those percentages of its designed gains (docs/control.md "Gains as settings")."""
        st = self.rig.fw.settings
        out: dict[str, int] = {}
        for name in GAIN_FIELDS:
            v = int(getattr(st, name))
            if v != GAIN_PCT_DEFAULT:
                out[name] = v
        return out

    @property
    def pty_path(self) -> str:
        """Path of the pseudo-terminal (``--pty``), or '' without one."""
        if self.bridge is None:
            return ""
        return str(self.bridge.link or self.bridge.path)

    @property
    def cycles(self) -> int:
        return self.rig.mcu.cycles

    def schedule(self, cycle: int, fn: Callable[[int], None]) -> None:
        self.rig.mcu.schedule(cycle, fn)

    def run_until(self, cycle: int) -> None:
        self.rig.mcu.run_until(cycle)

    def poll_io(self) -> None:
        """Move bytes between the pty and USART0, and camera frames to their client."""
        if self.bridge is not None:
            self.bridge.poll()
        if self.camera is not None:
            self.camera.poll()

    def usart0_write(self, data: bytes) -> None:
        self.rig.usart0_write(data)

    def on_usart0_tx(self, fn: Callable[[int], None]) -> None:
        self.rig.on_usart0_tx(fn)

    def set_stick_source(self, source: PilotSticks) -> None:
        """Hand the pilot's sticks to the rig every :data:`RC_UPDATE_S` (public API only)."""
        f = self.f_cpu
        period = round(RC_UPDATE_S * f)
        rig = self.rig

        def update(_seq: int) -> None:
            now = rig.mcu.cycles
            rig.set_rc_channels(source.channels_at_cycle(now))
            rig.mcu.schedule(now + period, update)

        update(0)

    def on_law_step(self, fn: Callable[[int, Any, Any, Any, Any], None]) -> None:
        self._law_fns.append(fn)

    def _law(self, cycle: int, inputs: Any, state: Any, outputs: Any, state_next: Any) -> None:
        for fn in self._law_fns:
            fn(cycle, inputs, state, outputs, state_next)

    def schedule_plant_event(self, spec: PlantEventSpec, t_abs_s: float) -> None:
        self.rig.plant.schedule(plant_event(spec, t_abs_s))
        if spec.kind == "arm_drop":  # its BL-Ctrl leaves the bus with the arm: NACKs from then
            self.rig.blctrl[spec.propeller - 1].nack_from_cycle = round(t_abs_s * self.f_cpu)

    def truth(self) -> dict[str, tuple[float, ...]]:
        tr = self.rig.plant.truth
        return {
            "pos": tr.position_m,
            "vel": tr.velocity_m_s,
            "euler": tr.euler_rad,
            "rates": tr.body_rates_rad_s,
            "rotor": tr.rotor_speed_rad_s,
        }

    def rotor_effectiveness(self) -> tuple[float, ...]:
        """The plant's true effectiveness of rotors 1..6 now (0 = lost or dropped)."""
        return self.rig.plant.rotor_effectiveness

    def adaptive_out(self) -> Any:
        """The firmware's ``AdaptiveOutputs`` of its latest frame, or None (no adaptive law
        in this firmware, or not armed): ``fw.adaptive_out``, set by the firmware wiring."""
        return getattr(self.rig.fw, "adaptive_out", None)

    def fc_mode(self) -> int:
        return int(self.rig.fw.modes.mode)

    def plant_crashed(self) -> bool:
        return bool(self.rig.plant.truth.crashed)

    def crash_reason(self) -> str:
        return str(self.rig.plant.truth.crash_reason)

    def counters(self) -> tuple[int, int, float]:
        c = self.rig.counters()
        return int(c["overruns"]), int(c["loop_max_cycles"]), float(c["handler_load"])

    def serial_counters(self) -> dict[str, int]:
        """USART0's drops, counted where they happen (``summary.json``'s ``serial``)."""
        fw = self.rig.fw
        b = self.bridge.counters() if self.bridge is not None else {}
        return {
            "link_dropped": int(b.get("bytes_dropped", 0)),
            "tx_unread": int(b.get("tx_dropped", 0)),
            "rx_overruns": int(self.rig.mcu.usart0.overruns),
            "answers_dropped": int(fw.serial.answers_dropped),
            "serial_errors": int(fw.serial.errors()),
        }

    def close(self) -> None:
        if self.bridge is not None:
            self.bridge.close()
        if self.camera is not None:
            self.camera.close()
