"""Plant-model uncertainty: draw the plant's parameters per run, the firmware stays nominal.

Information: the firmware's integer law was designed from ``plant.params.HEXA_XL``
(``firmware/law_constants.py`` is generated from it); a flight normally flies
exactly that plant, so model error is zero. :func:`draw_params` returns a copy of
the nominal parameters with each field of an uncertainty *group* multiplied by
``1 + u``, ``u`` uniform in ``[-r, +r]`` (``r`` the group's relative half-width,
:data:`DEFAULT_UNCERTAINTY`: 10 % everywhere), drawn from a NumPy generator seeded
with the variation seed alone (same seed, same plant). Fields are drawn in the
fixed order of :data:`GROUPS`, one draw per field, so adding a group at the end
does not change the draws of the others.

Battery state of charge is clipped to at most 1 (a draw above full charge is a
full battery).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import numpy as np

from plant.params import HEXA_XL, HexacopterParams

GROUPS: dict[str, tuple[str, ...]] = {
    "mass": ("mass_kg",),
    "inertia": ("inertia_xx_kg_m2", "inertia_yy_kg_m2", "inertia_zz_kg_m2"),
    "rotor_thrust": ("blade_lift_slope_per_rad",),
    "rotor_torque": ("blade_profile_drag_coeff",),
    "motor_tau": ("motor_time_constant_s",),
    "motor_back_emf": ("motor_back_emf_v_s_per_rad",),
    "sensor_bias": ("gyro_neutral_spread_v", "accel_neutral_spread_v"),
    "sensor_noise": ("gyro_noise_deg_s_rms", "accel_noise_g_rms", "pressure_sensor_noise_v_rms"),
    "battery_soc": ("battery_initial_soc",),
    "body_drag": ("body_drag_coeff_x", "body_drag_coeff_y", "body_drag_coeff_z"),
}
"""Uncertainty group -> the ``HexacopterParams`` fields it scales (each drawn on its own).
Rotor constants vary through the blade-element inputs they derive from (lift slope for
thrust, profile drag for torque); ``sensor_bias`` scales the spread from which the plant's
seed draws each sensor's zero offset."""

DEFAULT_UNCERTAINTY: dict[str, float] = dict.fromkeys(GROUPS, 0.10)
"""Relative half-width per group when a sweep does not say: +-10 % everywhere."""

_UPPER: dict[str, float] = {"battery_initial_soc": 1.0}


class VariationError(ValueError):
    """An unknown uncertainty group or an impossible half-width (the message says which)."""


def check_uncertainty(uncertainty: Mapping[str, float]) -> dict[str, float]:
    """Validate group names and half-widths (0 <= r < 1); return a plain dict."""
    out: dict[str, float] = {}
    for name, r in uncertainty.items():
        if name not in GROUPS:
            raise VariationError(
                f"unknown plant uncertainty group {name!r}; known: {', '.join(GROUPS)}"
            )
        if isinstance(r, bool) or not isinstance(r, int | float) or not 0.0 <= float(r) < 1.0:
            raise VariationError(f"plant uncertainty {name} must be a number in [0, 1), got {r!r}")
        out[name] = float(r)
    return out


def draw_params(
    seed: int,
    uncertainty: Mapping[str, float] | None = None,
    nominal: HexacopterParams = HEXA_XL,
) -> tuple[HexacopterParams, dict[str, float]]:
    """The plant of variation ``seed``: (params, {field: drawn value}) (see the module docstring)."""
    unc = check_uncertainty(DEFAULT_UNCERTAINTY if uncertainty is None else uncertainty)
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([int(seed), 0x5EED])))
    changes: dict[str, float] = {}
    for group, fields in GROUPS.items():
        for f in fields:
            u = float(rng.uniform(-1.0, 1.0))  # always drawn: fixed stream layout
            r = unc.get(group, 0.0)
            if r == 0.0:
                continue
            value = float(getattr(nominal, f)) * (1.0 + r * u)
            value = min(value, _UPPER.get(f, value))
            changes[f] = value
    return dataclasses.replace(nominal, **changes), changes
