"""The scenario library: every closed-loop flight ``fcemu fly`` knows, in one registry.

Information: a :class:`Scenario` is data. It names the pilot's stick timeline
(:mod:`emulator.testbed.flight.pilot`), the vision computer's plan
(:mod:`emulator.testbed.flight.vision`), the plant events (faults and disturbances,
applied by the rig through ``plant/events.py``) and the settling criteria the
summary measures. Times inside a trial are seconds relative to the trial
start, the thesis's ``t = 0`` of figures 6.7-6.18 ("from steady hover, at
t = 1 s ..."); the pilot timeline places the trial start after boot, arming,
take-off and a settling hover (label ``trial``).

Every scenario flies the whole sequence a pilot would: the firmware boots and
calibrates with the vehicle level on the ground, the pilot arms with the stick
command, raises the throttle, switches altitude hold (and, where vision is
used, position hold) on, and the trial starts once the hover has settled.

Disturbances are steps held to the end of the flight (the thesis does not say
they are removed); "settles back" means the regulated quantity returns into its
band (integral action absorbs the sustained disturbance).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Literal

from emulator.testbed.flight.pilot import PilotBuilder, PilotTimeline
from emulator.testbed.flight.vision import VisionPlan, Waypoint
from vision.mission import CIRCUIT, Mission

G_M_S2 = 9.80665
"""Standard gravity, m/s^2 (the disturbances of figures 6.10-6.12 are in g)."""


@dataclass(frozen=True)
class PilotProfile:
    """The pilot's way of getting from reset to a steady hover (one place to tune it).

    ``boot_s``: time on the ground before arming (firmware initialisation and
    sensor calibration), s. Take-off is flown in altitude hold: the pilot
    switches it on and raises the throttle to ``climb_throttle`` (0..1000;
    above the law's mid-stick dead band it commands a climb rate, and on the
    ground it is also the open-loop collective that lifts the vehicle off) for
    ``climb_s``, then centres it at ``hover_throttle`` (the law's
    ``THROTTLE_MID``: hold altitude) and waits ``settle_s`` before the trial.
    """

    boot_s: float = 3.0
    climb_throttle: int = 700
    climb_s: float = 4.0
    hover_throttle: int = 500
    settle_s: float = 8.0


PROFILE = PilotProfile()
"""The profile every scenario uses unless it says otherwise."""


@dataclass(frozen=True)
class PlantEventSpec:
    """A fault or disturbance at ``t_s`` (s since the trial start), in plant terms.

    ``kind``:

    * ``"propeller_effectiveness"``: ``propeller`` (1..6) produces
      ``effectiveness`` times its nominal thrust and torque (0 = total loss);
    * ``"body_acceleration"``: a force of ``mass * accel_m_s2`` along the body
      ``axis`` ("x", "y", "z"; negative = opposite the axis);
    * ``"angular_acceleration"``: a moment of ``inertia * accel_rad_s2`` about
      the body ``axis`` ("x" roll, "y" pitch, "z" yaw);
    * ``"arm_drop"``: the arm of ``propeller`` leaves with its rotor, motor and
      BL-Ctrl (thesis 7.2.1; mass, cg and inertia change, docs/plant.md).
    """

    t_s: float
    kind: Literal[
        "propeller_effectiveness", "body_acceleration", "angular_acceleration", "arm_drop"
    ]
    propeller: int = 0
    effectiveness: float = 1.0
    axis: Literal["", "x", "y", "z"] = ""
    accel_m_s2: float = 0.0
    accel_rad_s2: float = 0.0

    def describe(self) -> str:
        """One line for logs and the summary."""
        if self.kind == "propeller_effectiveness":
            return f"t={self.t_s:g}s propeller {self.propeller} at {self.effectiveness:.0%}"
        if self.kind == "arm_drop":
            return f"t={self.t_s:g}s arm {self.propeller} dropped (rotor, motor, BL-Ctrl)"
        if self.kind == "body_acceleration":
            return f"t={self.t_s:g}s {self.accel_m_s2 / G_M_S2:+.2f} g along body {self.axis}"
        return (
            f"t={self.t_s:g}s {math.degrees(self.accel_rad_s2):+.1f} deg/s^2 about body {self.axis}"
        )


Controller = Literal["baseline", "adaptive", "adaptive-frozen"]
CONTROLLERS: tuple[str, ...] = ("baseline", "adaptive", "adaptive-frozen")
"""The controllers a scenario or ``fcemu fly --controller`` can name."""

Signal = Literal["position", "horizontal", "altitude", "roll", "pitch", "yaw", "tilt"]


@dataclass(frozen=True)
class SettleSpec:
    """Settling criterion: ``signal``'s error stays within ``band`` from some time after ``after_s``.

    ``signal``: "position" (3-D distance to the target, m), "horizontal" (m),
    "altitude" (m), "roll" / "pitch" / "yaw" (angle from its pre-event value,
    deg), "tilt" (deg from level). ``after_s``: the event time (s since the
    trial start). The settling time is the time from ``after_s`` to the last
    exit from the band, measured on the trajectory (None if still outside at
    the end).
    """

    name: str
    signal: Signal
    band: float
    after_s: float


@dataclass(frozen=True)
class Scenario:
    """One flight (see the module docstring)."""

    name: str
    description: str
    figure: str
    pilot: PilotTimeline
    trial_s: float
    vision: VisionPlan | None = None
    events: tuple[PlantEventSpec, ...] = ()
    reversible_rotor: int = 0
    """NOT THE HARDWARE when non-zero: this rotor (1..6) may run in reverse (plant
    configuration "reversible", docs/plant.md); 0 = the hardware's BL-Ctrls."""
    settle: tuple[SettleSpec, ...] = ()
    sensor_noise: bool = True
    expect_stable: bool = True
    notes: str = ""
    extra: dict[str, float] = field(default_factory=dict)
    holds_altitude: bool = True
    """The trial holds an altitude (altitude hold on, throttle centred): the summary's
    altitude error means something. False for a scenario that climbs or lands in its
    trial (``takeoff-land``): ``max_altitude_error_m`` is then not reported."""
    battery_soc: float = 1.0
    """The pack's state of charge at power-on, 0..1 (plant ``battery_initial_soc``; 1.0 =
    full). ``low-battery-air`` starts near empty to meet the battery limit in the air."""
    controller: Controller = "baseline"
    """The FlightCtrl's controller (:data:`CONTROLLERS`): "baseline" (the LQG law and its
    fixed mixer), "adaptive" (the chapter-3 law's mixer 3.42 with adaptation on) or
    "adaptive-frozen" (the same path with adaptation off, THESIS_GAPS EXP-14 / 7.2.1);
    ``fcemu fly --controller`` overrides it."""

    @property
    def plant_config(self) -> str:
        """``"reversible"`` (a rotor may reverse), ``"arm-drop"`` (an arm drops) or
        ``"hardware"`` (hardware-faithful: no rotor reverses, all arms stay)."""
        if self.reversible_rotor:
            return "reversible"
        if any(e.kind == "arm_drop" for e in self.events):
            return "arm-drop"
        return "hardware"

    @property
    def trial_start_s(self) -> float:
        """Emulated time of the trial start (the thesis's t = 0), s since reset."""
        return self.pilot.label_times()["trial"]

    @property
    def default_seconds(self) -> float:
        """Emulated seconds a full run takes (boot to the end of the trial)."""
        return self.trial_start_s + self.trial_s


def _to_hover(b: PilotBuilder, profile: PilotProfile, pos_hold: bool) -> PilotBuilder:
    """Boot, arm, climb in altitude hold, centre the throttle, settle."""
    b.hold(profile.boot_s).arm()
    b.set(label="takeoff", throttle=profile.climb_throttle, alt_hold=True, ramp_s=0.5)
    b.hold(profile.climb_s)
    b.set(label="hover", throttle=profile.hover_throttle, pos_hold=pos_hold)
    return b.hold(profile.settle_s).mark("trial")


def hover_pilot(trial_s: float, pos_hold: bool = True, profile: PilotProfile = PROFILE):
    """Pilot: to a steady hover, then hands off for ``trial_s`` seconds."""
    return _to_hover(PilotBuilder(), profile, pos_hold).hold(trial_s).build()


def _trial_hover(
    name: str,
    description: str,
    figure: str,
    trial_s: float,
    events: tuple[PlantEventSpec, ...] = (),
    settle: tuple[SettleSpec, ...] = (),
    expect_stable: bool = True,
    vision: VisionPlan | None = None,
    notes: str = "",
) -> Scenario:
    return Scenario(
        name=name,
        description=description,
        figure=figure,
        pilot=hover_pilot(trial_s),
        trial_s=trial_s,
        vision=vision or VisionPlan(),
        events=events,
        settle=settle,
        expect_stable=expect_stable,
        notes=notes,
    )


EVENT_S = 1.0
"""Disturbance and fault time in every trial of figures 6.7-6.18, s after the trial start."""
TRIAL_S = 10.0
"""Length of a fault or rotational-disturbance trial, s."""
TRANSLATION_TRIAL_S = 20.0
"""Length of the 0.5 g trials (figures 6.10-6.12), s: the baseline needs about 10.5 s to
settle within 0.1 m of the hold point (measured, docs/flight.md)."""
LOW_BATTERY_SOC = 0.036
"""``low-battery-air``: the pack's charge at power-on [P]. At 3.6 % the unloaded pack
(open-circuit 3.444 V per cell, 13.78 V) is above the battery limit (4 x 3300 mV), so
the start is accepted; the take-off and the settling hover (about 13 s at about 14 A,
0.8 % of the 6.6 Ah) and the sag under load (20 mOhm ohmic, the polarisation building
with its 30 s time constant) take it below the warning during the take-off and below
the limit about 5 s into the trial (measured: docs/firmware.md "Battery limit")."""
LOW_BATTERY_TRIAL_S = 30.0
"""``low-battery-air``: trial length, s (the limit's descent from the hover height at
0.25 m/s and the touchdown rule take well under 20 s)."""
HORIZONTAL_BAND_M = 0.10
ALTITUDE_BAND_M = 0.10
ANGLE_BAND_DEG = 1.0


MISSION_LEG_S = 15.0
"""Emulated time allowed per landing of a mission, s: take-off and climb to 1 m (2 s),
a 2 m transit at 1 m/s with its overshoot and the settling within 0.1 m (4-7 s), the
descent at 0.42 m/s (2.5 s), the touchdown rule (0.45 s) and 0.5 s on the ground
(a circuit leg, take-off to take-off, took 10.3-16.8 s, mean 13.6 s, measured;
docs/vision.md)."""


def mission_scenario(mission: Mission, name: str, description: str) -> Scenario:
    """A scenario that flies ``mission`` through the vision computer: the pilot arms
    and leaves the sticks (throttle closed); the mission takes off, flies, lands."""
    b = PilotBuilder()
    # "takeoff" marks the hand-over: the vision computer takes off once the motors have
    # run for vision.mission.START_DELAY_S (the end of arm()'s spin-up wait, about now)
    b.hold(PROFILE.boot_s).arm().mark("takeoff").hold(0.5).mark("trial")
    trial_s = MISSION_LEG_S * len(mission.legs) + 5.0
    pilot = b.hold(trial_s).build()
    return Scenario(
        name=name,
        description=description,
        figure="6.5/6.6" if mission is CIRCUIT else "",
        pilot=pilot,
        trial_s=trial_s,
        vision=VisionPlan(rate_hz=60.0, hold_s=-1e9, send_velocity=True, mission=mission),
        holds_altitude=False,
        notes="flown with --vision model (the mission runs on the vision computer)",
    )


def _build() -> dict[str, Scenario]:
    out: list[Scenario] = []

    out.append(
        _trial_hover(
            "hover",
            "steady hover with altitude and position hold (vision stand-in), sensor noise on",
            "",
            60.0,
        )
    )

    # --- attitude steps (altitude hold on, no vision: the sticks command attitude) --
    b = PilotBuilder()
    _to_hover(b, PROFILE, pos_hold=False)
    step = 400  # stick units: 0.4 x the settings' full-stick angle (10 deg with the default 25)
    b.hold(1.0).set(label="roll_step", roll=step).hold(2.0).set(roll=0).hold(2.0)
    b.set(label="pitch_step", pitch=step).hold(2.0).set(pitch=0).hold(2.0)
    b.set(label="yaw_step", yaw=step).hold(2.0).set(yaw=0).hold(3.0)
    out.append(
        Scenario(
            name="attitude-steps",
            description="roll, pitch and yaw stick steps of 0.4 full deflection, 2 s each, in attitude mode",
            figure="",
            pilot=b.build(),
            trial_s=b.t_s - b.build().label_times()["trial"],
            vision=None,
        )
    )

    # --- take-off, altitude hold, landing -----------------------------------------
    b = PilotBuilder()
    _to_hover(b, PROFILE, pos_hold=False)
    # descend in altitude hold: throttle below the dead band commands a sink rate
    b.hold(10.0).set(label="descend", throttle=300).hold(8.0)
    b.set(label="touchdown", throttle=0).hold(3.0).disarm().hold(2.0)
    tl = b.build()
    out.append(
        Scenario(
            name="takeoff-land",
            description="arm, take off, hold altitude 10 s, descend, land and disarm by stick",
            figure="",
            pilot=tl,
            trial_s=b.t_s - tl.label_times()["trial"],
            vision=None,
            holds_altitude=False,
        )
    )

    # --- battery limit (thesis 5.2.2 "warnings and/or limits") -------------------
    b = PilotBuilder()
    _to_hover(b, PROFILE, pos_hold=True)
    # the pilot holds the hover (altitude and position hold); the firmware's limit brings
    # the vehicle down and idles the motors; the pilot stops them by stick at the end
    b.hold(LOW_BATTERY_TRIAL_S - 4.0).set(label="stop", throttle=0).disarm().hold(1.0)
    lb = b.build()
    out.append(
        Scenario(
            name="low-battery-air",
            description=(
                "hover with altitude and position hold from a nearly empty pack: low-battery"
                " warning, then"
                " the battery limit's descent and touchdown, motors stopped by stick"
            ),
            figure="",
            pilot=lb,
            trial_s=b.t_s - lb.label_times()["trial"],
            vision=VisionPlan(),
            holds_altitude=False,
            battery_soc=LOW_BATTERY_SOC,
            notes="firmware.modes.BATTERY_LIMIT_MV_PER_CELL; docs/firmware.md 'Battery limit'",
        )
    )

    # --- failure trials, figures 6.7-6.9 (non-adaptive baseline) ------------------
    out.append(
        _trial_hover(
            "fail-prop1",
            "total loss of propeller 1 at t=1 s from hover, non-adaptive baseline",
            "6.7",
            TRIAL_S,
            events=(
                PlantEventSpec(EVENT_S, "propeller_effectiveness", propeller=1, effectiveness=0.0),
            ),
            expect_stable=False,
            notes="recorded whatever it does: the baseline is not expected to survive",
        )
    )
    out.append(
        _trial_hover(
            "fail-prop2",
            "total loss of propeller 2 at t=1 s from hover, non-adaptive baseline",
            "6.8",
            TRIAL_S,
            events=(
                PlantEventSpec(EVENT_S, "propeller_effectiveness", propeller=2, effectiveness=0.0),
            ),
            expect_stable=False,
        )
    )
    partial = {1: 0.7, 2: 0.8, 3: 0.9, 5: 1.1, 6: 1.2}
    out.append(
        _trial_hover(
            "fail-partial",
            "propellers 1,2,3,5,6 at 70/80/90/110/120 % effectiveness at t=1 s (figure 6.9)",
            "6.9",
            TRIAL_S,
            events=tuple(
                PlantEventSpec(EVENT_S, "propeller_effectiveness", propeller=p, effectiveness=e)
                for p, e in partial.items()
            ),
            settle=(
                SettleSpec("horizontal", "horizontal", HORIZONTAL_BAND_M, EVENT_S),
                SettleSpec("altitude", "altitude", ALTITUDE_BAND_M, EVENT_S),
            ),
        )
    )

    # --- disturbances, figures 6.10-6.16 -----------------------------------------
    half_g = 0.5 * G_M_S2
    for name, fig, axis, sign, what in (
        ("dist-x", "6.10", "x", 1.0, "along the x body axis"),
        ("dist-y", "6.11", "y", 1.0, "along the y body axis"),
        ("dist-z", "6.12", "z", -1.0, "opposite the z body axis"),
    ):
        settle = (
            (SettleSpec("altitude", "altitude", ALTITUDE_BAND_M, EVENT_S),)
            if axis == "z"
            else (SettleSpec("horizontal", "horizontal", HORIZONTAL_BAND_M, EVENT_S),)
        )
        out.append(
            _trial_hover(
                name,
                f"0.5 g acceleration {what} from t=1 s, from hover",
                fig,
                TRANSLATION_TRIAL_S,
                events=(
                    PlantEventSpec(
                        EVENT_S, "body_acceleration", axis=axis, accel_m_s2=sign * half_g
                    ),
                ),
                settle=settle,
            )
        )
    for name, fig, axis, deg_s2, signal, stable in (
        ("dist-roll", "6.13", "x", 20.0, "roll", True),
        ("dist-pitch", "6.14", "y", 20.0, "pitch", True),
        ("dist-yaw5", "6.15", "z", 5.0, "yaw", True),
        ("dist-yaw18", "6.16", "z", 18.0, "yaw", False),
    ):
        out.append(
            _trial_hover(
                name,
                f"{deg_s2:g} deg/s^2 {signal} acceleration from t=1 s, from hover",
                fig,
                TRIAL_S,
                events=(
                    PlantEventSpec(
                        EVENT_S,
                        "angular_acceleration",
                        axis=axis,
                        accel_rad_s2=math.radians(deg_s2),
                    ),
                ),
                settle=(
                    SettleSpec(signal, signal, ANGLE_BAND_DEG, EVENT_S),  # type: ignore[arg-type]
                    SettleSpec("horizontal", "horizontal", HORIZONTAL_BAND_M, EVENT_S),
                ),
                expect_stable=stable,
                notes="" if stable else "the thesis reports this response as unstable",
            )
        )

    # --- transits, figures 6.17 and 6.18 ------------------------------------------
    offset = (4.0, 2.0, -1.0)  # 4 m north, 2 m east, 1 m up (NED)
    for name, fig, vxy, vz, trial in (
        ("transit-slow", "6.17", 1.0, 0.5, 15.0),
        ("transit-fast", "6.18", 2.85, 1.0, 12.0),
    ):
        out.append(
            _trial_hover(
                name,
                f"from hover at t=1 s: 1 m up, 4 m north, 2 m east at {vxy:g} m/s lateral, {vz:g} m/s vertical",
                fig,
                trial,
                vision=VisionPlan(
                    waypoints=(Waypoint(EVENT_S, offset),),
                    transit_xy_m_s=vxy,
                    transit_z_m_s=vz,
                ),
                settle=(SettleSpec("position", "position", HORIZONTAL_BAND_M, EVENT_S),),
                expect_stable=True,
                notes="" if vxy < 2 else "the thesis reports this response as nearly unstable",
            )
        )
    # --- plant configurations for a total loss (FTC-8, thesis 1.4.6 and 7.2.1) ----------
    for k, fig in ((1, "6.7"), (2, "6.8")):
        opp = (k + 2) % 6 + 1
        out.append(
            _trial_hover(
                f"fail-prop{k}-armdrop",
                f"propeller {k} lost at t=1 s together with its arm, motor and BL-Ctrl"
                " (arm drop, thesis 7.2.1): mass, cg and inertia change",
                fig,
                TRIAL_S,
                events=(PlantEventSpec(EVENT_S, "arm_drop", propeller=k),),
                expect_stable=False,
                notes="hardware-faithful BL-Ctrls; the cg moves away from the lost rotor",
            )
        )
        out.append(
            dataclasses.replace(
                get_from(out, f"fail-prop{k}"),
                name=f"fail-prop{k}-reversible",
                description=f"total loss of propeller {k} at t=1 s; rotor {opp} may reverse"
                " (NOT THE HARDWARE: MK BL-Ctrls cannot)",
                reversible_rotor=opp,
            )
        )
    ptt = (
        PlantEventSpec(EVENT_S, "propeller_effectiveness", propeller=1, effectiveness=0.5),
        PlantEventSpec(4.0, "propeller_effectiveness", propeller=1, effectiveness=0.0),
    )
    out.append(
        _trial_hover(
            "fail-prop1-partial-then-total",
            "propeller 1 at 50 % at t=1 s, then 0 % at t=4 s (thesis 7.1.1), hardware plant",
            "",
            TRIAL_S,
            events=ptt,
            expect_stable=False,
        )
    )
    out.append(
        dataclasses.replace(
            out[-1],
            name="fail-prop1-partial-then-total-reversible",
            description="propeller 1 at 50 % at t=1 s, then 0 % at t=4 s; rotor 4 may reverse"
            " (NOT THE HARDWARE)",
            reversible_rotor=4,
        )
    )
    out.append(
        _trial_hover(
            "fail-prop1-partial-then-armdrop",
            "propeller 1 at 50 % at t=1 s, then its arm drops at t=4 s (thesis 7.1.1, 7.2.1)",
            "",
            TRIAL_S,
            events=(ptt[0], PlantEventSpec(4.0, "arm_drop", propeller=1)),
            expect_stable=False,
        )
    )

    # --- the same trials flown by the adaptive law (thesis chapter 3, issue 16) ---------
    base = [s for s in out if s.figure or s.name.startswith("fail-prop1-partial")]
    base.insert(0, out[0])  # hover: the 60 s hover with adaptation on
    for sc in base:
        out.append(with_controller(sc, "adaptive"))
    out.append(with_controller(get_from(out, "transit-fast"), "adaptive-frozen"))

    # --- the autonomous circuit of 6.3.2 (figures 6.5, 6.6) -------------------------------
    out.append(
        mission_scenario(
            CIRCUIT,
            "circuit",
            "vision-commanded take-off, flight and landing at three sites, five circuits",
        )
    )
    return {s.name: s for s in out}


def get_from(scenarios: list[Scenario], name: str) -> Scenario:
    """The scenario called ``name`` in ``scenarios`` (while the registry is being built)."""
    return next(s for s in scenarios if s.name == name)


def with_controller(sc: Scenario, controller: str) -> Scenario:
    """``sc`` flown by ``controller``, named ``<name>-<controller>``.

    The one place that makes a controller variant of a scenario.
    """
    if controller not in CONTROLLERS:
        raise ValueError(f"controller must be one of {CONTROLLERS}, got {controller!r}")
    name = f"{sc.name}-{controller}"
    what = "adaptive law" if controller == "adaptive" else "adaptive law, adaptation frozen"
    desc = sc.description.replace("non-adaptive baseline", what)
    if desc == sc.description:
        desc = f"{sc.description}; {what}"
    return dataclasses.replace(sc, name=name, description=desc, controller=controller)  # type: ignore[arg-type]


def controller_of(sc: Scenario) -> str:
    """The controller ``sc`` is flown with (:attr:`Scenario.controller`)."""
    return sc.controller


def baseline_of(sc: Scenario) -> str:
    """Name of the baseline scenario ``sc`` is a controller variant of (``sc.name`` if none)."""
    c = controller_of(sc)
    suffix = f"-{c}"
    return sc.name[: -len(suffix)] if c != "baseline" and sc.name.endswith(suffix) else sc.name


SCENARIOS: dict[str, Scenario] = _build()
"""Every scenario, by name (``fcemu scenarios`` lists them in this order)."""


class UnknownScenario(KeyError):
    """A scenario name that is not in :data:`SCENARIOS` (the message lists the known ones)."""

    def __str__(self) -> str:
        return str(self.args[0])


def get(name: str) -> Scenario:
    """The scenario called ``name``; :class:`UnknownScenario` naming the known ones otherwise."""
    try:
        return SCENARIOS[name]
    except KeyError:
        known = ", ".join(SCENARIOS)
        raise UnknownScenario(f"unknown scenario {name!r}; known: {known}") from None
