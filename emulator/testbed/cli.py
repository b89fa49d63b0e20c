"""``fcemu``: the emulated FlightCtrl v2.1 (ATmega1284p) and its rig."""

from __future__ import annotations

import os
import sys
from collections.abc import Sequence

# One core: numpy's BLAS would otherwise start worker threads that spin beside the
# (single-threaded) emulation. Set before numpy is imported; a user's value wins.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from protocol.cli_support import run_cli  # noqa: E402 (after the environment)

DESCRIPTION = """\
The emulated MikroKopter FlightCtrl v2.1 of the Hexamac testbed: an
ATmega1284p at 20 MHz running the Hexamac firmware, coupled to a hexacopter
plant, speaking the MikroKopter serial protocol on a virtual serial port."""


def main(argv: Sequence[str] | None = None) -> int:
    return run_cli("fcemu", DESCRIPTION, "emulator.testbed.commands", argv)


if __name__ == "__main__":
    sys.exit(main())
