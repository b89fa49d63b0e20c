"""The horizontal touchdown speed above which the plant's airframe tips over.

Usage (from the repository root)::

    python scripts/touchdown_tip_speed.py [--descent 0.5] [--directions 12]

The plant (``plant.hexacopter``) models three feet with spring-damper contact and
Coulomb friction (``plant.params``: ``leg_feet_m``, ``ground_friction_coeff``) and calls a
propeller striking the ground a crash. This script drops the airframe, motors off, with
its feet 5 mm above the ground, at a descent of ``--descent`` m/s and a horizontal speed
in each of ``--directions`` directions, and bisects the lowest horizontal speed at which
the plant reports a flip. The smallest over all directions is the summary's
``CRASH_TOUCHDOWN_HORIZONTAL_M_S`` (``emulator/testbed/flight/summary.py``), which names the
run that produced it; ``tests/test_fly_summary.py`` checks it against the plant.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from plant.hexacopter import Hexacopter  # noqa: E402

FEET_CLEARANCE_M = 0.005
"""Height of the feet above the ground when the drop starts, m."""
SETTLE_S = 1.5
"""Emulated time after the drop in which a flip must happen, s."""


def flips(speed_m_s: float, heading_rad: float, descent_m_s: float) -> bool:
    """True if the plant tips over after touching down at ``speed_m_s`` towards
    ``heading_rad`` (body x = 0, body y = pi/2) and ``descent_m_s`` down, motors off."""
    h = Hexacopter()
    s = h.state_vector()[:12]
    feet_z = max(f[2] for f in h.params.leg_feet_m)
    s[8] = -(feet_z + FEET_CLEARANCE_M)
    s[0] = speed_m_s * math.cos(heading_rad)
    s[1] = speed_m_s * math.sin(heading_rad)
    s[2] = descent_m_s
    h.set_state(s, [0.0] * 6)
    h.advance_to(h.time_s + SETTLE_S)
    return bool(h.truth.crashed)


def tip_speed(heading_rad: float, descent_m_s: float, lo: float = 0.0, hi: float = 4.0) -> float:
    """Lowest horizontal speed (m/s, to 0.01) that flips the airframe towards ``heading_rad``."""
    if not flips(hi, heading_rad, descent_m_s):
        return math.inf
    while hi - lo > 0.01:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if flips(mid, heading_rad, descent_m_s) else (mid, hi)
    return hi


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--descent", type=float, default=0.5, help="descent speed, m/s (default 0.5)")
    ap.add_argument("--directions", type=int, default=12, help="headings tried (default 12)")
    a = ap.parse_args(argv)
    speeds = []
    for k in range(a.directions):
        hd = 2 * math.pi * k / a.directions
        v = tip_speed(hd, a.descent)
        speeds.append(v)
        print(f"heading {math.degrees(hd):5.0f} deg: tips from {v:.2f} m/s", flush=True)
    print(f"lowest: {min(speeds):.2f} m/s (descent {a.descent} m/s, motors off)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
