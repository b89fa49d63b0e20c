"""Missions: landing sites, heights, speeds and repeats, flown through the vision link.

Information: thesis 6.3.2 (figures 6.5, 6.6) flies a routine under control of the
vision package: an aggressive take-off with altitude hold, a flight to the first of
three landing sites, descent and landing, a take-off again within two seconds to the
next site, the circuit repeated (five times, abstract 0.5). This module is that
routine for the vision computer (:class:`vision.computer.VisionComputer`):

* :func:`load_mission` reads a mission file (TOML or JSON, layout in docs/vision.md,
  "Missions") into a :class:`Mission`, checking every field; a bad file is a
  :class:`MissionError` with one line naming the file, the field and the reason;
* :class:`MissionTargets` is the computer's ``Targets``: per estimate it gives the
  target and the 'b' flag bits take off (``B_TAKEOFF``) and land (``B_LAND``), and it
  follows the FlightCtrl's 'E' status (mode, in air) to know when the motors run,
  when the vehicle is airborne and when the FlightCtrl has detected a touchdown.

Frames: sites are north / east in the vision map's frame (the marker's, thesis 4.3.2),
metres; heights are above the ground as the estimate saw it when the mission started
(the vehicle standing on the ground), so the map's scale error scales them too.

States of :class:`MissionTargets`, in order, for every leg (site) of every repeat:

``wait``    motors not yet running (the pilot arms; position valid, no request);
``takeoff`` the take-off bit, target straight above the vehicle at the height, until
            the estimate is within :data:`CLIMB_FRACTION` of the height;
``transit`` the take-off bit, target the site at the height, until the horizontal
            estimate is within :data:`ARRIVE_M` of it;
``settle``  the same for ``settle_s`` without leaving :data:`SETTLE_M` (else back to
            ``transit``);
``land``    the land bit, target the site :data:`LAND_BELOW_M` under the ground, until
            the FlightCtrl reports it is no longer in the air (its touchdown detector,
            ``firmware.modes``);
``ground``  no request, ``ground_s`` (the thesis: a take-off again within two seconds),
            then ``takeoff`` for the next site, or ``done`` after the last landing.

A vehicle that reports "not in air" during ``transit`` or ``settle`` has landed by the
FlightCtrl's rule for a long vision loss (docs/vision.md); the mission then goes back
to ``takeoff`` where it stands (the climb first, then the same site).

Units: metres, seconds (the caller's clock), NED (down positive).
"""

from __future__ import annotations

import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

B_TAKEOFF = 0x10
B_LAND = 0x20
"""'b' flag bits (``protocol.messages.VisionEstimate``)."""
MODE_RUNNING = 2
"""'E' mode of running motors."""
LAND_BELOW_M = 0.3
"""The land target is this far under the ground, m: the protocol's convention for a
'b' land request (``firmware.modes.LAND_BELOW_MM``, docs/vision.md), which the
FlightCtrl's touchdown rule relies on."""
CLIMB_FRACTION = 0.7
"""The take-off climbs straight up to this fraction of the height before the transit
starts [P], so the feet leave the ground before the vehicle moves sideways."""
ARRIVE_M = 0.05
"""Horizontal estimate within this distance of the site: arrived, m [P] (a quarter of
the thesis's 20 cm landing accuracy)."""
SETTLE_M = 0.10
"""The hover over the site must stay within this distance for ``settle_s`` before the
landing starts, m [P]; leaving it is a new transit (a transit at 1 m/s overshoots a
site by up to 0.7 m and swings back: measured on the circuit, where a landing started
at the first crossing touched down 0.32 m from the site)."""
START_DELAY_S = 1.0
"""Motors running this long before the first take-off, s (the BL-Ctrls' spin-up,
``firmware.modes.STARTING_MS`` 0.5 s, and a margin)."""
MAX_COORD_M = 30.0
"""Largest site coordinate or height, m ('b' carries +-32.767 m in mm)."""

_TOP_KEYS = {
    "name": str,
    "height_m": float,
    "transit_xy_m_s": float,
    "transit_z_m_s": float,
    "repeats": int,
    "ground_s": float,
    "settle_s": float,
    "sites": list,
}
_SITE_KEYS = {"name": str, "north_m": float, "east_m": float}
_LIMITS: dict[str, tuple[float, float]] = {
    "height_m": (0.3, 10.0),
    "transit_xy_m_s": (0.1, 10.0),
    "transit_z_m_s": (0.1, 5.0),
    "repeats": (1, 100),
    "ground_s": (0.0, 2.0),
    "settle_s": (0.0, 30.0),
    "north_m": (-MAX_COORD_M, MAX_COORD_M),
    "east_m": (-MAX_COORD_M, MAX_COORD_M),
}
"""Accepted ranges [P]: the transit speeds within what the FlightCtrl takes ('n',
0.05..10 m/s); ``ground_s`` at most the thesis's 2 s between touchdown and take-off."""


class MissionError(ValueError):
    """A mission file that cannot be flown; ``str()`` is one line."""


@dataclass(frozen=True)
class Site:
    """A landing site: ``north_m`` / ``east_m`` in the map frame, m."""

    name: str
    north_m: float
    east_m: float


@dataclass(frozen=True)
class Mission:
    """The routine (module docstring): ``sites`` visited in order, ``repeats`` times."""

    sites: tuple[Site, ...]
    name: str = "mission"
    height_m: float = 1.0
    transit_xy_m_s: float = 1.0
    transit_z_m_s: float = 0.5
    repeats: int = 1
    ground_s: float = 0.5
    settle_s: float = 1.0

    @property
    def legs(self) -> list[Site]:
        """Every landing in order (sites x repeats)."""
        return list(self.sites) * self.repeats


def parse_mission(data: Any, source: str = "mission") -> Mission:
    """A :class:`Mission` from the decoded file ``data``; :class:`MissionError` otherwise."""

    def bad(where: str, why: str) -> MissionError:
        return MissionError(f"{source}: {where}: {why}")

    if not isinstance(data, dict):
        raise bad("top level", "must be a table of mission fields")
    if "mission" in data and isinstance(data["mission"], dict):  # [mission] table form
        extra = {k: v for k, v in data.items() if k != "mission"}
        data = {**data["mission"], **extra}
    values: dict[str, Any] = {}
    for key, value in data.items():
        if key not in _TOP_KEYS:
            raise bad(key, f"unknown field (known: {', '.join(sorted(_TOP_KEYS))})")
        values[key] = _check(key, value, _TOP_KEYS[key], bad)
    raw_sites = values.pop("sites", None)
    if not raw_sites:
        raise bad("sites", "at least one landing site is needed")
    sites = []
    for i, s in enumerate(raw_sites):
        where = f"sites[{i}]"
        if not isinstance(s, dict):
            raise bad(where, "must be a table with north_m and east_m")
        for key in s:
            if key not in _SITE_KEYS:
                raise bad(f"{where}.{key}", "unknown field (known: east_m, name, north_m)")
        for key in ("north_m", "east_m"):
            if key not in s:
                raise bad(where, f"missing {key}")
        sv = {k: _check(f"{where}.{k}", v, _SITE_KEYS[k], bad) for k, v in s.items()}
        sites.append(Site(str(sv.get("name", f"site {i + 1}")), sv["north_m"], sv["east_m"]))
    return Mission(sites=tuple(sites), **values)


def _check(key: str, value: Any, kind: type, bad: Any) -> Any:
    leaf = key.rsplit(".", 1)[-1]
    if kind is str:
        if not isinstance(value, str):
            raise bad(key, "must be a string")
        return value
    if kind is list:
        if not isinstance(value, list):
            raise bad(key, "must be a list of sites")
        return value
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise bad(key, f"must be a number, got {value!r}")
    if kind is int and not (isinstance(value, int) or float(value).is_integer()):
        raise bad(key, f"must be a whole number, got {value!r}")
    v = int(value) if kind is int else float(value)
    if not math.isfinite(v):
        raise bad(key, f"must be finite, got {value!r}")
    lo, hi = _LIMITS[leaf]
    if not lo <= v <= hi:
        raise bad(key, f"must be in {lo:g}..{hi:g}, got {value!r}")
    return v


def load_mission(path: str | Path) -> Mission:
    """Read a mission file: ``.json`` as JSON, anything else as TOML."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else exc
        raise MissionError(f"{p}: cannot read: {reason}") from None
    try:
        data = json.loads(text) if p.suffix.lower() == ".json" else tomllib.loads(text)
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as exc:
        kind = "JSON" if p.suffix.lower() == ".json" else "TOML"
        raise MissionError(f"{p}: not valid {kind}: {str(exc).splitlines()[0]}") from None
    return parse_mission(data, str(p))


CIRCUIT = Mission(
    name="circuit",
    sites=(Site("A", 2.0, 0.0), Site("B", 1.0, 1.7), Site("C", 0.0, 0.0)),
    height_m=1.0,
    transit_xy_m_s=1.0,
    transit_z_m_s=0.5,
    repeats=5,
    ground_s=0.5,
    settle_s=1.0,
)
"""Thesis 6.3.2: three landing sites, five circuits (15 landings). The sites and height
are THESIS_GAPS EXP-5's [P] example ((0, 0), (2, 0), (1, 1.7) m, 1 m): the vehicle
starts at (0, 0), the marker, so the circuit ends where it began."""


@dataclass
class Landing:
    """One landing as the vision computer saw it: ``site`` index into the legs."""

    leg: int
    site: Site
    land_s: float
    """When the land bit was first sent, s."""
    touchdown_s: float | None = None
    """When the FlightCtrl first reported "not in air", s."""
    estimate_m: tuple[float, float, float] | None = None
    """The estimate at the touchdown report (map frame), m."""
    takeoff_cmd_s: float | None = None
    """When the next leg's take-off bit was first sent, s."""
    takeoff_s: float | None = None
    """When the FlightCtrl next reported "in air" (the next leg's take-off), s."""


@dataclass
class MissionTargets:
    """The vision computer's ``Targets`` for a :class:`Mission` (module docstring)."""

    mission: Mission
    send_velocity: bool = True
    send_attitude: bool = False
    state: str = "wait"
    leg: int = 0
    nav_flags: int = 0
    """The 'b' flag bits of the last update (take off / land)."""
    ground_d_m: float | None = None
    """The estimate's down coordinate on the ground at the start (mean of the estimates
    while waiting for the motors), m."""
    target_m: tuple[float, float, float] | None = None
    landings: list[Landing] = field(default_factory=list)
    log: list[tuple[float, str]] = field(default_factory=list)
    """(time, state entered) of every transition."""
    fc_mode: int = 0
    fc_in_air: bool = False
    _since: float = 0.0
    _running_since: float | None = None
    _hold_xy: tuple[float, float] = (0.0, 0.0)
    _ground_sum: float = 0.0
    _ground_n: int = 0

    @property
    def transit_m_s(self) -> tuple[float, float]:
        return (self.mission.transit_xy_m_s, self.mission.transit_z_m_s)

    @property
    def done(self) -> bool:
        return self.state == "done"

    def on_status(self, mode: int, requests: int, t_s: float) -> None:
        """An 'E' from the FlightCtrl: its mode and request bits (bit 2 in air)."""
        self.fc_mode = mode
        in_air = bool(requests & 4)
        if in_air and not self.fc_in_air and self.landings:
            last = self.landings[-1]
            if last.touchdown_s is not None and last.takeoff_s is None:
                last.takeoff_s = t_s
        self.fc_in_air = in_air
        if mode == MODE_RUNNING:
            if self._running_since is None:
                self._running_since = t_s
        else:
            self._running_since = None

    def target_at(self, _t_s: float) -> tuple[float, float, float] | None:
        """The target sent last (NED, m), for the flight record."""
        return self.target_m

    def _enter(self, state: str, t_s: float) -> None:
        self.state = state
        self._since = t_s
        self.log.append((t_s, state))

    def update(
        self, t_s: float, estimate_m: tuple[float, float, float], in_air: bool
    ) -> tuple[bool, tuple[float, float, float] | None]:
        m = self.mission
        n, e, d = estimate_m
        if self.state == "wait":  # the ground: the mean of the estimates before take-off
            self._ground_sum += d
            self._ground_n += 1
            self.ground_d_m = self._ground_sum / self._ground_n
            self._hold_xy = (n, e)
        g = self.ground_d_m if self.ground_d_m is not None else d
        up = g - m.height_m
        legs = m.legs
        st = self.state
        if st == "wait":
            self.nav_flags = 0
            self.target_m = (self._hold_xy[0], self._hold_xy[1], g + LAND_BELOW_M)
            rs = self._running_since
            if rs is not None and t_s - rs >= START_DELAY_S:
                self._hold_xy = (n, e)
                self._enter("takeoff", t_s)
                st = self.state
        if st == "takeoff":
            self.nav_flags = B_TAKEOFF
            self.target_m = (self._hold_xy[0], self._hold_xy[1], up)
            if self.fc_in_air and g - d >= CLIMB_FRACTION * m.height_m:
                self._enter("transit", t_s)
                st = self.state
        if st in ("transit", "settle") and not self.fc_in_air:
            # landed without being asked (the FlightCtrl's rule after a long vision loss):
            # climb again where it stands before flying on, as after a planned landing
            self._hold_xy = (n, e)
            self._enter("takeoff", t_s)
            self.nav_flags = B_TAKEOFF
            self.target_m = (n, e, up)
            return True, self.target_m
        if st in ("transit", "settle"):
            site = legs[self.leg]
            self.nav_flags = B_TAKEOFF
            self.target_m = (site.north_m, site.east_m, up)
            near = math.hypot(n - site.north_m, e - site.east_m) <= ARRIVE_M
            far = math.hypot(n - site.north_m, e - site.east_m) > SETTLE_M
            if st == "transit" and near:
                self._enter("settle", t_s)
            elif st == "settle" and far:
                self._enter("transit", t_s)
            elif st == "settle" and t_s - self._since >= m.settle_s:
                self._enter("land", t_s)
                self.landings.append(Landing(self.leg, site, t_s))
            st = self.state
        if st == "land":
            site = legs[self.leg]
            self.nav_flags = B_LAND
            self.target_m = (site.north_m, site.east_m, g + LAND_BELOW_M)
            if not self.fc_in_air and t_s > self._since:
                last = self.landings[-1]
                last.touchdown_s = t_s
                last.estimate_m = estimate_m
                self._hold_xy = (site.north_m, site.east_m)
                self._enter("ground", t_s)
                st = self.state
        if st == "ground":
            self.nav_flags = 0
            if t_s - self._since >= m.ground_s:
                if self.leg + 1 < len(legs):
                    self.landings[-1].takeoff_cmd_s = t_s
                    self.leg += 1
                    self._hold_xy = (n, e)
                    self._enter("takeoff", t_s)
                    self.nav_flags = B_TAKEOFF
                    self.target_m = (n, e, up)
                else:
                    self._enter("done", t_s)
        if self.state == "done":
            self.nav_flags = 0
        return True, self.target_m
