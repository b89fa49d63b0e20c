"""``fcgs mission URL FILE --camera HOST:PORT``: fly a mission file through the vision link.

Information: thesis 6.3.2 flies a routine "under control from the vision package":
take-off, flight to each of three landing sites, landing, take-off again within two
seconds, repeated. This command is the vision computer of ``fcgs vision`` (the same
camera, PTAM model, EKF, serial link and options) with the mission's state machine
(``vision.mission.MissionTargets``) choosing the targets and the 'b' take-off and land
bits, and the mission's transit speeds sent as 'n'. It replaces ``fcgs vision`` on the
link (one process owns the FlightCtrl's USART0).

The mission file (TOML or JSON, docs/vision.md "Missions") is read and checked before
anything is opened: a bad file is one line on stderr naming the field, exit status 1.
The mission starts when the FlightCtrl reports its motors running (the pilot arms,
throttle closed) and ends after the last landing: then one line per landing (site,
when the FlightCtrl reported the touchdown, the *estimated* horizontal distance from
the site, the time on the ground until the FlightCtrl reported "in air" again) and exit
status 0; a run that ends before the mission is done exits with status 1.
"""

from __future__ import annotations

import argparse
import math
import sys

from ground_station.commands import vision as vision_cmd
from protocol.cli_support import CliError
from vision.mission import MissionError, MissionTargets, load_mission

NAME = "mission"
HELP = "fly a mission file (landing sites, heights, speeds, repeats) through the vision link"
DESCRIPTION = """\
Be the vision computer (as fcgs vision) and fly the mission in FILE (TOML or JSON:
landing sites, height, transit speeds, repeats; docs/vision.md "Missions"): take-off,
flight to each site, landing, take-off again, as in thesis 6.3.2.

examples:
  fcemu run --pty --link ./fc --camera-port 5770          # terminal 1
  fcgs mission ./fc circuit.toml --camera 127.0.0.1:5770   # terminal 2 (then arm)"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("url", help="serial device path or pyserial URL of the FlightCtrl")
    parser.add_argument("file", help="the mission file (.toml, or .json)")
    vision_cmd.add_computer_arguments(parser)


def run(args: argparse.Namespace) -> int:
    try:
        mission = load_mission(args.file)
    except MissionError as exc:
        raise CliError(str(exc)) from None
    targets = MissionTargets(mission)
    print(
        f"fcgs mission: {mission.name}: {len(mission.sites)} sites x {mission.repeats} = "
        f"{len(mission.legs)} landings, height {mission.height_m:g} m, transit "
        f"{mission.transit_xy_m_s:g} / {mission.transit_z_m_s:g} m/s; waiting for the "
        "motors to run",
        file=sys.stderr,
        flush=True,
    )
    how, _ = vision_cmd.serve(args, targets, NAME, finished=lambda: targets.done)
    for k, ld in enumerate(targets.landings, 1):
        if ld.touchdown_s is None or ld.estimate_m is None:
            print(f"landing {k} at {ld.site.name}: no touchdown reported")
            continue
        err = math.hypot(ld.estimate_m[0] - ld.site.north_m, ld.estimate_m[1] - ld.site.east_m)
        ground = (
            f", in the air again after {ld.takeoff_s - ld.touchdown_s:.2f} s"
            if ld.takeoff_s is not None
            else ""
        )
        print(
            f"landing {k} at {ld.site.name}: touchdown at {ld.touchdown_s:.2f} s, "
            f"estimated {err * 100:.1f} cm from the site{ground}"
        )
    if not targets.done:
        print(
            f"fcgs mission: {how} before the mission was done "
            f"({len([x for x in targets.landings if x.touchdown_s is not None])} of "
            f"{len(mission.legs)} landings)",
            file=sys.stderr,
        )
        return 1
    return 0
