"""One run of a sweep: the scenario changed by the run's axes, flown in a child process.

Information: :func:`run_task` is the Dask task. It turns a :class:`~.spec.Run`
(as a dict) into one result row and never raises: a run that raises becomes a
row with ``status = "error"`` and the exception's text, one that outlives the
sweep's ``timeout_s`` becomes ``status = "timeout"``. The flight itself runs in
a child process (``python -m emulator.testbed.sweep.execute``, the request as
JSON on stdin, the summary as JSON on stdout) so that a hung run can be killed
without killing the Dask worker and a crash of the emulator cannot take the worker
down. The child exits when its parent dies (a killed worker leaves no orphan).

:func:`apply_axes` is what every axis means (``docs/sweeps.md`` repeats it):

* ``disturbance.g`` / ``disturbance.deg_s2``: the magnitude of the scenario's
  body-acceleration (in g) / angular-acceleration (deg/s^2) events, sign and
  axis kept; ``disturbance.scale`` multiplies both kinds;
* ``transit.speed_m_s`` / ``transit.z_m_s``: the vision plan's transit speeds;
* ``fault.rotor`` (with ``fault.effectiveness``, default 0 = total loss,
  ``fault.t_s``, default 1 s after the trial start, and ``fault.total_after_s``:
  partial first, total loss that much later): an added propeller event;
* ``plant.<group>``: the nominal fields of the group times the value;
* ``baseline.gain_scale``: every gain setting ``gain_<axis>_<term>_pct`` of the EEPROM
  the firmware boots from is ``round(100 S)`` (0..200: the law's designed gains times S;
  the law flown is the firmware's own, compiled when the build is);
* ``settings.<gain field>``: that one gain setting (after ``baseline.gain_scale``);
* ``adaptive.gamma`` (1/s), ``adaptive.eps`` ((rad/s)^2), ``adaptive.lambda_min``,
  ``adaptive.lambda_max``, ``adaptive.abandon``: the adaptive law's live settings
  (``spec.ADAPTIVE_SETTINGS``).

Settings axes change the EEPROM image the firmware boots from (as ``fcemu fly --params``),
checked with the firmware's ``validate`` first, so the compiled firmware flies them; the
summary's ``params`` names the fields that differ from the factory settings.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import platform
import socket
import subprocess
import sys
import threading
import time
import traceback
from pathlib import Path
from typing import Any

from emulator.testbed.flight.scenarios import G_M_S2, SCENARIOS, PlantEventSpec, Scenario
from emulator.testbed.sweep.spec import AXES, Run, adaptive_settings
from emulator.testbed.sweep.variation import GROUPS, draw_params
from plant.params import HEXA_XL, HexacopterParams
from protocol.messages import GAIN_FIELDS

SETTLE_NAMES: tuple[str, ...] = tuple(
    sorted({s.name for sc in SCENARIOS.values() for s in sc.settle})
)
"""Every settling criterion of the scenario library: one ``settling_<name>_s`` column each."""
PLANT_FIELDS: tuple[str, ...] = tuple(f for fields in GROUPS.values() for f in fields)
"""The plant parameters recorded per row (``plant_<field>``, the value flown)."""


TOOK_OFF_M = 0.3
"""Height above the resting height at the trial start above which a run counts as airborne, m
(the pilot's take-off climbs about 2 m; a drawn plant too heavy for its rotors stays low)."""


def trial_height_m(traj: dict[str, Any], trial_start_s: float) -> float:
    """Height of the cg above its resting height at reset, at the trial start (m, up)."""
    import numpy as np

    t = traj["t_s"]
    if not len(t):
        return 0.0
    i = min(int(np.searchsorted(t, trial_start_s)), len(t) - 1)
    z = traj["pos_ned_m"][:, 2]
    return float(z[0] - z[i])


def axis_column(axis: str) -> str:
    """The dataset column of an axis: ``fault.rotor`` -> ``fault_rotor``, ``plant.mass`` ->
    ``plant_mass_scale``."""
    col = axis.replace(".", "_")
    return col + "_scale" if axis.startswith("plant.") else col


def apply_axes(scenario: Scenario, params: dict[str, Any]) -> Scenario:
    """The scenario as the run's axes change it (see the module docstring)."""
    events = list(scenario.events)
    g = params.get("disturbance.g")
    d = params.get("disturbance.deg_s2")
    scale = params.get("disturbance.scale")
    out_ev: list[PlantEventSpec] = []
    for e in events:
        if e.kind == "body_acceleration":
            a = e.accel_m_s2
            if g is not None:
                a = math.copysign(float(g) * G_M_S2, a if a != 0 else 1.0)
            if scale is not None:
                a *= float(scale)
            e = dataclasses.replace(e, accel_m_s2=a)
        elif e.kind == "angular_acceleration":
            a = e.accel_rad_s2
            if d is not None:
                a = math.copysign(math.radians(float(d)), a if a != 0 else 1.0)
            if scale is not None:
                a *= float(scale)
            e = dataclasses.replace(e, accel_rad_s2=a)
        out_ev.append(e)
    if "fault.rotor" in params:
        t = float(params.get("fault.t_s", 1.0))
        eff = float(params.get("fault.effectiveness", 0.0))
        rotor = int(params["fault.rotor"])
        out_ev.append(
            PlantEventSpec(t, "propeller_effectiveness", propeller=rotor, effectiveness=eff)
        )
        after = params.get("fault.total_after_s")
        if after is not None:
            out_ev.append(
                PlantEventSpec(
                    t + float(after), "propeller_effectiveness", propeller=rotor, effectiveness=0.0
                )
            )
    vision = scenario.vision
    if vision is not None and ("transit.speed_m_s" in params or "transit.z_m_s" in params):
        vision = dataclasses.replace(
            vision,
            transit_xy_m_s=float(params.get("transit.speed_m_s", vision.transit_xy_m_s or 1.0)),
            transit_z_m_s=float(params.get("transit.z_m_s", vision.transit_z_m_s or 0.5)),
        )
    return dataclasses.replace(scenario, events=tuple(out_ev), vision=vision)


def plant_params(run: Run) -> HexacopterParams:
    """The plant this run flies: drawn (if varied), then the ``plant.<group>`` axes."""
    params = HEXA_XL
    if run.plant_variation_seed is not None:
        params, _ = draw_params(run.plant_variation_seed, run.uncertainty)
    fixed = {}
    for a, v in run.params.items():
        if a.startswith("plant."):
            for f in GROUPS[a.split(".", 1)[1]]:
                fixed[f] = float(getattr(HEXA_XL, f)) * float(v)
    return dataclasses.replace(params, **fixed) if fixed else params


def gain_pct(scale: float) -> int:
    """The gain setting of ``baseline.gain_scale`` ``scale``: 100 x scale to the nearest
    integer, halves up (0..200 for scale 0..2)."""
    return int(math.floor(100.0 * scale + 0.5))


def settings_overrides(run: Run) -> dict[str, int]:
    """The settings fields the run's axes set: every gain from ``baseline.gain_scale``,
    then each ``settings.<field>`` axis, then the adaptive law's (``adaptive.*``, in the
    settings' units: ``spec.adaptive_settings``); empty: the factory settings."""
    out: dict[str, int] = {}
    s = run.params.get("baseline.gain_scale")
    if s is not None:
        out.update({name: gain_pct(float(s)) for name in GAIN_FIELDS})
    for a, v in run.params.items():
        if a.startswith("settings."):
            out[a.split(".", 1)[1]] = int(v)
    out.update(adaptive_settings(run.params))
    return out


def settings_image(run: Run) -> tuple[bytes | None, dict[str, int]]:
    """The EEPROM image of the run's settings (None: no settings axis) and the fields that
    differ from the factory settings of its controller and law; ``ValueError`` with the
    firmware's reason for a block it would refuse."""
    from emulator.testbed.flight.backend import CONTROLLER_FACTORY
    from firmware import eeprom as fw_eeprom
    from firmware.law.laws import LAW_NAMES

    given = settings_overrides(run)
    if not given:
        return None, {}
    controller = str(run.params.get("controller", SCENARIOS[run.scenario].controller))
    law = str(run.params.get("law", "hexamac"))
    base = fw_eeprom.defaults(CONTROLLER_FACTORY[controller], LAW_NAMES.index(law)).as_dict()
    values = {**base, **given}
    field, reason = fw_eeprom.validate(values)
    if field != fw_eeprom.FIELD_NONE:
        name = fw_eeprom.SETTINGS_FIELDS[field]
        raise ValueError(f"the firmware refuses {name} = {values[name]}: {reason}")
    changed = {n: values[n] for n in fw_eeprom.SETTINGS_FIELDS if values[n] != base[n]}
    return fw_eeprom.make_image(fw_eeprom.Settings(values)), changed


def base_row(run: Run, sweep_id: str = "") -> dict[str, Any]:
    """The run's parameters as a row (every axis column, the plant flown, the seeds)."""
    row: dict[str, Any] = {
        "run_index": run.index,
        "sweep_id": sweep_id,
        "sweep_seed": run.sweep_seed,
        "scenario": run.scenario,
        "seed": run.seed,
        "seconds_requested": run.seconds,
        "plant_variation_seed": run.plant_variation_seed,
        "controller": run.params.get("controller", SCENARIOS[run.scenario].controller),
        "law": run.params.get("law", "hexamac"),
    }
    for a in AXES:
        if a in ("seed", "controller", "law"):
            continue
        if a.startswith("settings.") and a not in run.params:
            continue  # 27 gain settings: a column only for those the sweep sets
        row[axis_column(a)] = run.params.get(a)
    p = plant_params(run)
    for f in PLANT_FIELDS:
        row[f"plant_{f}"] = float(getattr(p, f))
    return row


def summary_row(summary: dict[str, Any]) -> dict[str, Any]:
    """``summary.json`` flattened: scalars as they are, settling times one column each,
    lists and tables as JSON text, and the whole summary in ``summary_json``."""
    from emulator.testbed.flight.summary import json_ready

    s = json_ready(summary)
    row: dict[str, Any] = {}
    for name in SETTLE_NAMES:
        row[f"settling_{name}_s"] = None
    for k, v in s.items():
        if k == "settling_s":
            for name, t in (v or {}).items():
                row[f"settling_{name}_s"] = t
        elif isinstance(v, dict | list):
            row[k] = json.dumps(v, sort_keys=True)
        elif k not in ("seed", "scenario"):
            row[k] = v
    row["summary_json"] = json.dumps(s, sort_keys=True, allow_nan=False)
    return row


# --- the child process --------------------------------------------------------------------


def _watch_parent() -> None:
    """Exit when the parent (the Dask worker) dies: no orphaned flights."""
    parent = os.getppid()

    def loop() -> None:
        while True:
            time.sleep(1.0)
            if os.getppid() != parent:
                os._exit(3)

    threading.Thread(target=loop, daemon=True).start()


def fly_run(run: Run, out_dir: Path | None = None) -> dict[str, Any]:
    """Fly ``run`` in this process; the summary (and, with ``out_dir``, the run's files)."""
    from emulator.testbed.flight import runner
    from emulator.testbed.flight.backend import RigBackend
    from emulator.testbed.flight.backend import plant_params as configured

    image, changed = settings_image(run)
    scenario = apply_axes(SCENARIOS[run.scenario], run.params)
    backend = RigBackend(
        seed=run.seed,
        sensor_noise=scenario.sensor_noise,
        params=configured(scenario, plant_params(run)),  # + the scenario's reversible rotor
        controller=str(run.params.get("controller", scenario.controller)),
        law=str(run.params.get("law", "hexamac")),
        **({"eeprom_image": image} if image is not None else {}),
    )
    try:
        result = runner.fly(backend, scenario, seconds=run.seconds, seed=run.seed)
    finally:
        backend.close()
    result.summary["params"] = changed
    result.summary["trial_height_m"] = trial_height_m(result.trajectory, scenario.trial_start_s)
    result.summary["took_off"] = bool(result.summary["trial_height_m"] > TOOK_OFF_M)
    if out_dir is not None:
        runner.write_result(result, out_dir)
    return result.summary


def child_main() -> int:
    """Entry of the child: request JSON on stdin, one JSON line on stdout."""
    _watch_parent()
    req = json.loads(sys.stdin.read())
    run = Run.from_dict(req["run"])
    out_dir = Path(req["out_dir"]) if req.get("out_dir") else None
    try:
        summary = fly_run(run, out_dir)
        reply: dict[str, Any] = {"status": "ok", "summary": summary}
    except BaseException as exc:  # noqa: BLE001 - every failure becomes a row
        tb = traceback.extract_tb(exc.__traceback__)
        where = f" (at {Path(tb[-1].filename).name}:{tb[-1].lineno})" if tb else ""
        reply = {
            "status": "error",
            "error": f"{type(exc).__name__}: {exc}{where}",
            "traceback": traceback.format_exc(limit=8),
        }
    from emulator.testbed.flight.summary import json_ready

    sys.stdout.write("\n" + json.dumps(json_ready(reply), allow_nan=False) + "\n")
    sys.stdout.flush()
    return 0


def child_command() -> list[str]:
    return [sys.executable, "-m", "emulator.testbed.sweep.execute"]


def child_env(run: Run) -> dict[str, str]:
    """The child's environment: one BLAS thread, this tree first on the path (a gain axis
    flies through the settings, so the compiled build stays usable)."""
    env = dict(os.environ)
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    root = str(Path(__file__).resolve().parents[3])
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


def run_in_child(run: Run, timeout_s: float, out_dir: Path | None = None) -> dict[str, Any]:
    """Fly ``run`` in a child process: the reply dict (status ok / error / timeout)."""
    req = json.dumps({"run": run.to_dict(), "out_dir": str(out_dir) if out_dir else None})
    try:
        proc = subprocess.run(
            child_command(),
            input=req,
            capture_output=True,
            text=True,
            timeout=timeout_s,
            env=child_env(run),
        )
    except subprocess.TimeoutExpired:
        return {
            "status": "timeout",
            "error": f"run exceeded the per-run timeout of {timeout_s:g} s",
        }
    lines = [ln for ln in proc.stdout.splitlines() if ln.strip()]
    if proc.returncode == 0 and lines:
        try:
            return dict(json.loads(lines[-1]))
        except json.JSONDecodeError:
            pass
    tail = (proc.stderr.strip().splitlines() or ["no output"])[-1]
    return {"status": "error", "error": f"the run's process exited with {proc.returncode}: {tail}"}


def run_task(run_dict: dict[str, Any], timeout_s: float, sweep_id: str = "") -> dict[str, Any]:
    """The Dask task: one run -> one row (never raises; see the module docstring)."""
    t0 = time.time()
    run = Run.from_dict(run_dict)
    try:
        row = base_row(run, sweep_id)
    except Exception as exc:  # noqa: BLE001
        row = {"run_index": run.index, "scenario": run.scenario, "seed": run.seed}
        reply: dict[str, Any] = {"status": "error", "error": f"{type(exc).__name__}: {exc}"}
    else:
        reply = run_in_child(run, timeout_s)
    row["status"] = reply["status"]
    row["error"] = reply.get("error")
    if reply["status"] == "ok":
        row.update(summary_row(reply["summary"]))
        row["survived"] = not bool(row.get("crashed"))
    else:
        row["survived"] = None
    row["task_wall_s"] = time.time() - t0
    row["worker_host"] = socket.gethostname()
    row["worker_python"] = platform.python_version()
    return row


if __name__ == "__main__":
    sys.exit(child_main())
