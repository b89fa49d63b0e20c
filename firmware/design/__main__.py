"""``python3 -m firmware.design``: derive, compare, quantise and write the law's constants."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from firmware.design import emit, gains
from firmware.design.quantise import quantise

FIRMWARE_DIR = Path(__file__).resolve().parent.parent


def _stem(law: str) -> str:
    return "law_constants" + ("" if law == "hexamac" else "_" + law.replace("-", "_"))


DEFAULT_PY: dict[str, Path] = {law: FIRMWARE_DIR / f"{_stem(law)}.py" for law in gains.LAWS}
"""The generated Python constants of each law (``gains.LAWS``): ``firmware/law_constants.py``,
``law_constants_thesis.py``, ``law_constants_thesis_printed.py``."""
DEFAULT_H: dict[str, Path] = {law: FIRMWARE_DIR / "avr" / f"{_stem(law)}.h" for law in gains.LAWS}
"""The generated C headers of each law (``firmware/avr/law_constants*.h``)."""


def report(d: gains.FloatDesign) -> str:
    """Thesis tables 6.1 / 6.2 beside the continuous LQR gains and the gains ``d`` flies."""
    flown = {"hexamac": "128 Hz LQR", "thesis": "tables, k_rdot 0"}.get(d.law, "tables")
    lines = [
        f"law {d.law}: {emit.LAW_TITLES[d.law]}",
        f"plant: tau = {d.phys.motor_tau_s} s, m = {d.phys.mass_kg} kg, "
        f"hover omega = {d.phys.omega_hover_rad_s:.1f} rad/s, frame {1 / d.t_s:.0f} Hz",
        "",
        f"yaw spin-up reaction beta = {gains.yaw_reaction_ratio(d.phys):.2f} "
        "(table model: lag only; design model: with the rotors' reaction, 2.14)",
        "",
        f"{'axis':10s} {'gain':10s} {'table':>9s} {'tbl model':>9s} {'LQR cont':>9s} "
        f"{'flown':>9s}  (flown = {flown})",
    ]
    for axis, names in gains.GAIN_NAMES.items():
        table = gains.TABLE_GAINS[axis]
        for i, n in enumerate(names):
            lines.append(
                f"{axis:10s} {n:10s} {table[i]:9.3f} {d.k_table_model[axis][i]:9.3f} "
                f"{d.k_cont[axis][i]:9.3f} {d.k_disc[axis][i]:9.3f}"
            )
        poles = ", ".join(f"{p.real:.2f}{p.imag:+.2f}j" for p in d.poles[axis])
        lines.append(f"{'':10s} closed-loop poles of the flown gains (discrete, as s): {poles}")
    lines.append("")
    lines.append(f"attitude observer M (pdot, p) = {np.array2string(d.att_m['roll'], precision=4)}")
    lines.append(
        f"altitude observer M baro (w, z, bias) = {np.array2string(d.alt_m_baro, precision=4)}"
    )
    lines.append(
        f"altitude observer M pos (w, z, bias) = {np.array2string(d.alt_m_pos, precision=4)}"
    )
    lines.append(f"position observer M (v, x, bias) = {np.array2string(d.pos_m, precision=4)}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python3 -m firmware.design", description=__doc__)
    ap.add_argument(
        "--law",
        choices=(*gains.LAWS, "all"),
        default=None,
        help="which law's constants (default: all; hexamac when --out or a --c-header PATH "
        "is given)",
    )
    ap.add_argument(
        "--out", type=Path, default=None, help="Python constants file to write (one law only)"
    )
    ap.add_argument(
        "--c-header",
        nargs="?",
        const="",
        default=None,
        metavar="PATH",
        help="also write the C header (default path "
        + ", ".join(str(p.relative_to(FIRMWARE_DIR.parent)) for p in DEFAULT_H.values())
        + ")",
    )
    ap.add_argument("--check", action="store_true", help="write nothing; exit 1 if a file is stale")
    ap.add_argument("--quiet", action="store_true", help="do not print the gain comparison")
    args = ap.parse_args(argv)
    explicit = args.out is not None or bool(args.c_header)
    law = args.law if args.law is not None else ("hexamac" if explicit else "all")
    if law == "all" and explicit:
        print("--out and --c-header PATH name one law's file: give --law too", file=sys.stderr)
        return 2
    stale = 0
    for name in gains.LAWS if law == "all" else (law,):
        d = gains.design(law=name)
        constants = quantise(d)
        if not args.quiet:
            print(report(d) + "\n")
        out = args.out if args.out is not None else DEFAULT_PY[name]
        text = emit.python_source(constants, name)
        if args.check:
            current = out.read_text() if out.exists() else ""
            if current != text:
                print(f"{out} is stale: run python3 -m firmware.design", file=sys.stderr)
                stale += 1
            continue
        header = None
        if args.c_header is not None:
            header = Path(args.c_header) if args.c_header else DEFAULT_H[name]
        try:
            out.write_text(text)
            if header is not None:
                header.parent.mkdir(parents=True, exist_ok=True)
                header.write_text(emit.c_header(constants, name))
        except OSError as e:
            print(f"cannot write: {e}", file=sys.stderr)
            return 1
        if not args.quiet:
            print(f"wrote {out}" + (f" and {header}" if header else "") + "\n")
    return 1 if stale else 0


if __name__ == "__main__":
    sys.exit(main())
