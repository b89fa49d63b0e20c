"""Scheduled events of the plant: propeller faults and disturbances (thesis figures 6.7-6.18).

Information
-----------
Each event is a small frozen dataclass; ``Hexacopter.schedule(event)`` queues it
and the plant applies it at the first step boundary at or after ``t_s``.
Vectors are in the frame named by the field (``body``: x forward, y right,
z down; ``ned``: north, east, down). A disturbance with ``duration_s`` acts
on [t_s, t_s + duration_s); overlapping disturbances add up.
Bad arguments raise ``ValueError`` with a one-line message.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from plant.params import ROTOR_COUNT


def _check_time(t_s: float, duration_s: float | None = None) -> None:
    if not (isinstance(t_s, (int, float)) and math.isfinite(t_s) and t_s >= 0.0):
        raise ValueError(f"event time must be a finite number >= 0 s, got {t_s!r}")
    if duration_s is not None and not (
        isinstance(duration_s, (int, float)) and duration_s >= 0.0 and not math.isnan(duration_s)
    ):
        raise ValueError(f"event duration must be a number >= 0 s, got {duration_s!r}")


def _check_vector(name: str, vec: tuple[float, float, float]) -> tuple[float, float, float]:
    try:
        out = tuple(float(c) for c in vec)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be three numbers, got {vec!r}") from None
    if len(out) != 3 or not all(math.isfinite(c) for c in out):
        raise ValueError(f"{name} must be three finite numbers, got {vec!r}")
    return out  # type: ignore[return-value]


@dataclass(frozen=True)
class RotorEffectiveness:
    """From ``t_s`` on, rotor ``rotor`` (1..6) produces ``factor`` times its nominal
    aerodynamic thrust, drag, torque and rolling moment (1 = nominal, 0 = total loss,
    0.5 = half a propeller, as in figures 6.7-6.9)."""

    t_s: float
    rotor: int
    factor: float

    def __post_init__(self) -> None:
        _check_time(self.t_s)
        if not (isinstance(self.rotor, int) and 1 <= self.rotor <= ROTOR_COUNT):
            raise ValueError(f"rotor must be an integer 1..{ROTOR_COUNT}, got {self.rotor!r}")
        if not (
            isinstance(self.factor, (int, float))
            and math.isfinite(self.factor)
            and self.factor >= 0
        ):
            raise ValueError(
                f"effectiveness factor must be a finite number >= 0, got {self.factor!r}"
            )


@dataclass(frozen=True)
class ArmDrop:
    """At ``t_s`` the arm of rotor ``rotor`` (1..6) leaves with its rotor, motor and
    BL-Ctrl (thesis 7.2.1): the rotor's loads and speed go to zero for good, and the
    body's mass, cg and inertia become ``plant.params.arm_drop_params`` (derived in
    docs/plant.md). One arm per flight."""

    t_s: float
    rotor: int

    def __post_init__(self) -> None:
        _check_time(self.t_s)
        if not (isinstance(self.rotor, int) and 1 <= self.rotor <= ROTOR_COUNT):
            raise ValueError(f"rotor must be an integer 1..{ROTOR_COUNT}, got {self.rotor!r}")


@dataclass(frozen=True)
class BodyAcceleration:
    """A force m * ``vector_m_s2`` in the body frame during [t_s, t_s + duration_s)
    (e.g. 0.5 g along x, along y, or opposite z: ``(0, 0, -0.5 * g)``)."""

    t_s: float
    duration_s: float
    vector_m_s2: tuple[float, float, float]

    def __post_init__(self) -> None:
        _check_time(self.t_s, self.duration_s)
        object.__setattr__(self, "vector_m_s2", _check_vector("vector_m_s2", self.vector_m_s2))


@dataclass(frozen=True)
class AngularAcceleration:
    """A moment I * ``vector_rad_s2`` in the body frame during [t_s, t_s + duration_s)
    (e.g. 20 deg/s^2 about roll or pitch, 5 or 18 deg/s^2 about yaw)."""

    t_s: float
    duration_s: float
    vector_rad_s2: tuple[float, float, float]

    def __post_init__(self) -> None:
        _check_time(self.t_s, self.duration_s)
        object.__setattr__(
            self, "vector_rad_s2", _check_vector("vector_rad_s2", self.vector_rad_s2)
        )

    @classmethod
    def from_deg_s2(
        cls, t_s: float, duration_s: float, vector_deg_s2: tuple[float, float, float]
    ) -> AngularAcceleration:
        """Build from an angular acceleration in deg/s^2 (body roll, pitch, yaw)."""
        vec = _check_vector("vector_deg_s2", vector_deg_s2)
        return cls(t_s, duration_s, tuple(math.radians(c) for c in vec))  # type: ignore[arg-type]


@dataclass(frozen=True)
class Wind:
    """Air moving at ``velocity_ned_m_s`` (earth frame, the direction the air moves
    to) during [t_s, t_s + duration_s). It changes the hub and body air-relative
    velocities, hence rotor loads and body drag."""

    t_s: float
    velocity_ned_m_s: tuple[float, float, float]
    duration_s: float = math.inf

    def __post_init__(self) -> None:
        _check_time(self.t_s, self.duration_s)
        object.__setattr__(
            self, "velocity_ned_m_s", _check_vector("velocity_ned_m_s", self.velocity_ned_m_s)
        )


Event = RotorEffectiveness | ArmDrop | BodyAcceleration | AngularAcceleration | Wind
"""Any schedulable plant event."""
