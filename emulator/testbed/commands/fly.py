"""``fcemu fly``: fly a scenario in the closed loop and write its records.

Runs the emulated FlightCtrl against the plant with the scripted pilot and the
in-process vision computer, as fast as possible (or paced to the wall clock
with ``--pty``, to watch the debug stream live with ``fcgs log``), then prints
a summary and writes to ``--out`` (default ``runs/<scenario>``):
``summary.json``, ``serial_tx.hxraw`` (every byte the FlightCtrl sent on
USART0), ``trajectory.npz`` (truth and estimates), ``law_trace.npz`` (every
law step's integer inputs, state and outputs) and, with ``--plot``, PNG
figures laid out like the thesis's figures 6.7-6.18. See ``docs/flight.md``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from emulator.testbed.commands import _args
from protocol.cli_support import CliError

NAME = "fly"
HELP = "fly a closed-loop scenario (see 'fcemu scenarios') and write summary, capture, traces"
DESCRIPTION = __doc__


def add_arguments(parser: argparse.ArgumentParser) -> None:
    _args.allow_negative_numbers(parser)
    parser.add_argument("--scenario", required=True, metavar="NAME", help="scenario to fly")
    parser.add_argument(
        "--seconds",
        metavar="S",
        help="emulated seconds of the trial, counted from its start (t = 0 of the thesis's "
        "figures) after boot, take-off and settle (default: the scenario's trial length; "
        "'fcemu scenarios' lists both)",
    )
    parser.add_argument(
        "--seed", default="0", metavar="N", help=f"noise seed, 0..{_args.SEED_MAX} (default 0)"
    )
    parser.add_argument(
        "--out",
        type=Path,
        metavar="DIR",
        help="output directory (runs/<scenario>; checked for writing before the flight)",
    )
    parser.add_argument("--plot", action="store_true", help="also write PNG figures")
    parser.add_argument(
        "--compare",
        type=Path,
        action="append",
        metavar="RUN_DIR",
        help="with --plot: overlay this earlier run of the same scenario (or its baseline)"
        " and seed, e.g. runs/fail-prop1 beside fail-prop1-adaptive (repeatable)",
    )
    parser.add_argument(
        "--controller",
        metavar="NAME",
        help="baseline, adaptive or adaptive-frozen (default: the scenario's); the firmware "
        "is built with the matching factory settings (docs/control.md)",
    )
    parser.add_argument(
        "--law",
        choices=("hexamac", "thesis", "thesis-printed"),
        default=None,
        help="control law: hexamac (128 Hz LQR redesign, bias feed-forward, tilt "
        "compensation; default), thesis (tables 6.1 / 6.2 with k_rdot left out, the "
        "thesis's baseline) or thesis-printed (the tables exactly as printed: its yaw loop "
        "limit-cycles); the firmware is built with it as its factory setting 'law' "
        '(docs/control.md "Two laws"; the thesis laws run interpreted, so slower); with '
        "--params, the file's field 'law' decides (default hexamac)",
    )
    parser.add_argument(
        "--pty",
        action="store_true",
        help="expose USART0 on a pseudo-terminal and pace to real time (prints 'serial: <path>')",
    )
    parser.add_argument(
        "--speed", default="1", help="with --pty: emulated / wall time (default 1.0)"
    )
    parser.add_argument(
        "--strict", action="store_true", help="strict mode: dispatch every interrupt individually"
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument(
        "--plant-variation",
        type=int,
        metavar="SEED",
        help="draw the plant's parameters (+-10 %%, docs/sweeps.md) from SEED; the firmware "
        "keeps its nominal design (default: the nominal plant)",
    )
    parser.add_argument(
        "--vision",
        choices=("truth", "model", "external"),
        default="truth",
        help="who sends the scenario's vision estimates: 'truth' (the in-process stand-in: "
        "true position, no noise or delay; default), 'model' (the vision computer of "
        "fcgs vision in memory: PTAM error model + EKF on the FlightCtrl's IMU; docs/vision.md) "
        "or 'external' (none in the process: run fcgs vision on the --pty and --camera-port)",
    )
    parser.add_argument(
        "--latency",
        metavar="MS",
        help="with --vision model: capture to pose, ms (default one frame + 23 ms)",
    )
    from emulator.testbed.commands.run import add_camera_arguments, add_params_argument

    add_params_argument(parser, "flight")
    add_camera_arguments(parser)


def run(args: argparse.Namespace) -> int:
    from emulator.testbed.flight import runner
    from emulator.testbed.flight.scenarios import (
        UnknownScenario,
        get,
    )
    from emulator.testbed.flight.summary import format_summary

    try:
        scenario = get(args.scenario)
    except UnknownScenario as exc:
        raise CliError(str(exc)) from None
    if args.compare and not args.plot:
        raise CliError("--compare only draws into the --plot figure; add --plot")
    for d in args.compare or []:
        if not (d / "summary.json").is_file():
            raise CliError(f"--compare {d}: no summary.json there (not a fcemu fly run)")
    seconds = _args.seconds("--seconds", args.seconds)
    speed = _args.speed("--speed", args.speed, allow_max=False)
    seed = _args.seed("--seed", args.seed)
    from emulator.testbed.flight.scenarios import CONTROLLERS

    controller = scenario.controller if args.controller is None else args.controller
    if controller not in CONTROLLERS:
        raise CliError(f"--controller must be one of {', '.join(CONTROLLERS)}, got {controller!r}")
    out_dir: Path = args.out if args.out is not None else Path("runs") / scenario.name
    _args.check_output_dir("--out", out_dir)  # before the flight, not after it
    # --seconds counts from the trial start; the runner takes seconds since reset
    total = scenario.default_seconds if seconds is None else scenario.trial_start_s + seconds
    late = [e for e in scenario.events if e.t_s > total - scenario.trial_start_s]
    if late:
        print(
            f"fcemu fly: warning: --seconds {seconds:g} ends the trial before"
            f" {len(late)} of its events ({late[0].describe()}): they will not be flown",
            file=sys.stderr,
            flush=True,
        )
    from emulator.testbed.commands.run import camera_options

    camera_port, camera_rate = camera_options(args)
    if args.vision == "external" and not (args.pty and camera_port is not None):
        raise CliError("--vision external needs --pty and --camera-port (for fcgs vision)")
    latency_ms = None
    if args.latency is not None:
        latency_ms = _args.number("--latency", args.latency)
        if not 0 <= latency_ms <= 1000:
            raise CliError(f"--latency must be 0..1000 ms, got {args.latency}")
    try:
        from emulator.testbed.flight.backend import RigBackend, plant_params
    except ImportError as exc:
        raise CliError(f"the rig is not available: {exc}") from None

    rig_kwargs: dict[str, object] = {}
    law = "hexamac" if args.law is None else args.law
    params = None
    if args.params is not None:
        from emulator.testbed.commands.run import load_params

        params = load_params(args.params, controller, law)
        if args.controller is not None and params.controller != args.controller:
            raise CliError(
                f"--params {args.params}: ada_controller {params.values['ada_controller']} and"
                f" ada_enable {params.values['ada_enable']} fly {params.controller}, not"
                f" --controller {args.controller}; drop one"
            )
        controller = params.controller  # the EEPROM's settings choose the law flown
        from firmware.law.laws import LAW_NAMES

        if args.law is not None and LAW_NAMES[params.values["law"]] != args.law:
            raise CliError(
                f"--params {args.params}: law {params.values['law']} flies"
                f" {LAW_NAMES[params.values['law']]}, not --law {args.law}; drop one"
            )
        law = LAW_NAMES[params.values["law"]]
        rig_kwargs["eeprom_image"] = params.image()
    variation: dict[str, float] | None = None
    if args.plant_variation is not None:
        if not 0 <= args.plant_variation < 2**32:
            raise CliError(
                f"--plant-variation must be in 0..{2**32 - 1}, got {args.plant_variation}"
            )
        from emulator.testbed.sweep.variation import draw_params

        rig_kwargs["params"], variation = draw_params(args.plant_variation)
    if scenario.reversible_rotor:  # NOT THE HARDWARE (docs/plant.md)
        if "params" in rig_kwargs:
            rig_kwargs["params"] = plant_params(scenario, rig_kwargs["params"])  # type: ignore[arg-type]
        else:
            rig_kwargs["params"] = plant_params(scenario)
    try:
        backend = RigBackend(
            seed=seed,
            sensor_noise=scenario.sensor_noise,
            strict=True if args.strict else None,
            pty=args.pty,
            camera_port=camera_port,
            camera_rate=camera_rate,
            controller=controller,
            law=law,
            **rig_kwargs,
        )
    except (OSError, ValueError) as exc:
        raise CliError(f"cannot build the rig: {exc}") from None
    if args.pty:
        print(f"serial: {backend.pty_path}", flush=True)
    if backend.camera is not None:
        print(f"camera: {backend.camera.address}", flush=True)
    bar = None
    if not args.quiet and sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(total=round(total, 2), unit="s", desc=scenario.name, file=sys.stderr)

    def progress(t_s: float) -> None:
        if bar is not None:
            bar.n = round(t_s, 2)
            bar.refresh()

    try:
        result = runner.fly(
            backend,
            scenario,
            seconds=total,
            seed=seed,
            progress=progress,
            pace=speed if args.pty else None,
            io_poll=backend.poll_io if args.pty or backend.camera is not None else None,
            vision=args.vision,
            camera_rate=camera_rate,
            latency_ms=latency_ms,
        )
    finally:
        if bar is not None:
            bar.close()
        backend.close()
    if variation is not None:
        result.summary["plant_variation_seed"] = args.plant_variation
        result.summary["plant_params"] = variation
    if params is not None:
        result.summary["params_file"] = str(args.params)
        result.summary["params"] = dict(params.changed)
    try:
        compared = [runner.load_compared(d, result) for d in args.compare or []]
    except ValueError as exc:
        raise CliError(f"--compare: {exc}") from None
    try:
        files = runner.write_result(result, out_dir, plot=args.plot, compare=compared)
    except OSError as exc:  # a full disk: whole files only, no temporaries left
        raise CliError(f"cannot write to {out_dir}: {exc.strerror or exc}") from None
    print(format_summary(result.summary))
    if params is not None:
        from emulator.testbed.commands.run import describe_params

        print(f"  settings {describe_params(params)}")
    print(f"  wrote {', '.join(p.name for p in files.values())} to {out_dir}")
    return 0
