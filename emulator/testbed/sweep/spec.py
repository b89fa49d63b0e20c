"""The sweep file: a TOML description of many runs, validated, expanded into :class:`Run` s.

Information: a sweep file has three tables (``docs/sweeps.md`` has examples)::

    [sweep]
    scenarios = ["hover", "dist-x"]  # or scenario = "hover"
    seed = 1                          # the sweep seed (default 0)
    seconds = 20.0                    # emulated s per run from reset, boot included, or
    # trial_seconds = 4.0             # ... s of the trial, as fcemu fly --seconds counts
    #                                 # (one or neither; default: each scenario's length)
    sampling = "grid"                 # "grid": every combination; "random": seeded draws
    samples = 4                       # grid: runs per combination; random: runs in all
    timeout_s = 900                   # wall-clock limit of one run, s
    plant_variation = true            # draw the plant per run (the default)

    [uncertainty]                     # relative half-widths (default 0.10 for every group)
    mass = 0.10

    [axes]                            # grid: a list (or {min, max, steps}); random: a list
    "disturbance.g" = [0.25, 0.5]     # (uniform choice) or {min, max} (uniform); a scalar
    "fault.rotor" = [1, 2]            # is one fixed value

The axes (:data:`AXES`) and what they do to the scenario are in the table there.
Run ``i`` is the ``i``-th of: for ``grid``, every scenario (in the file's order)
times every combination of the axes (names sorted, values in the file's order)
times ``samples``; for ``random``, ``samples`` runs with the scenarios taken in
turn and every axis drawn from ``SeedSequence([seed, i, 1])``. Each run's noise
seed (unless a ``seed`` axis gives it) and its plant-variation seed derive from
the sweep seed and ``i`` alone, so a run is the same whether it is flown in a
sweep of 10 or of 10 000, and ``fcemu sweep SPEC --only i`` re-flies it alone.

:class:`SpecError` carries one line naming the file, the key and what is wrong.
"""

from __future__ import annotations

import hashlib
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from emulator.testbed.flight.scenarios import SCENARIOS, Scenario
from emulator.testbed.sweep.variation import (
    DEFAULT_UNCERTAINTY,
    GROUPS,
    VariationError,
    check_uncertainty,
)
from firmware.law.laws import LAW_NAMES
from protocol.messages import GAIN_FIELDS, GAIN_PCT_MAX

ADAPTIVE_SETTINGS: dict[str, tuple[str, float, str]] = {
    "adaptive.gamma": ("ada_gamma_q8", 256.0, "1/s"),
    "adaptive.eps": ("ada_eps_ru", 1.0 / 32.0, "(rad/s)^2"),
    "adaptive.lambda_min": ("ada_lambda_min_q14", 16384.0, ""),
    "adaptive.lambda_max": ("ada_lambda_max_q14", 16384.0, ""),
    "adaptive.abandon": ("ada_abandon_q14", 16384.0, ""),
}
"""Adaptive axis -> (settings field, factor from the natural unit to the field's integer,
unit): the value flown is ``round(value x factor)``, which must lie within the field's
``SETTINGS_LIMITS`` (gamma Q8, eps in RU = 32 (rad/s)^2, the rest Q14)."""


def adaptive_field_value(axis: str, value: float) -> int:
    """The settings integer of an adaptive axis value (``ValueError``, one line, outside
    the firmware's limits)."""
    from protocol.messages import SETTINGS_LIMITS

    name, factor, unit = ADAPTIVE_SETTINGS[axis]
    v = round(float(value) * factor)
    lo, hi = SETTINGS_LIMITS[name]
    if not lo <= v <= hi:
        u = f" {unit}" if unit else ""
        raise ValueError(
            f"{value:g}{u} is {name} {v}, outside the firmware's {lo}..{hi}"
            f" ({lo / factor:.10g}..{hi / factor:.10g}{u})"
        )
    return v


def adaptive_settings(params: dict[str, Any]) -> dict[str, int]:
    """The settings fields a run's adaptive axes set (empty without adaptive axes)."""
    return {
        ADAPTIVE_SETTINGS[a][0]: adaptive_field_value(a, v)
        for a, v in params.items()
        if a in ADAPTIVE_SETTINGS
    }


@dataclass(frozen=True)
class Axis:
    """One sweepable quantity: its kind, bounds and what it needs of a scenario."""

    kind: str
    """"float", "int", "str"."""
    lo: float = -math.inf
    hi: float = math.inf
    choices: tuple[str, ...] = ()
    doc: str = ""


GAIN_PCT_MIN = 0
"""Lowest gain setting (``protocol.messages.SETTINGS_LIMITS``: 0..GAIN_PCT_MAX)."""

AXES: dict[str, Axis] = {
    "seed": Axis("int", 0, 2**32 - 1, doc="noise seed of the plant's sensors (default: derived)"),
    "controller": Axis(
        "str",
        choices=("baseline", "adaptive", "adaptive-frozen"),
        doc="'baseline' (the LQR law), 'adaptive' (chapter 3) or 'adaptive-frozen'",
    ),
    "law": Axis(
        "str",
        choices=LAW_NAMES,
        doc="the LQR law flown: 'hexamac' (default), 'thesis' (tables 6.1/6.2, the thesis's "
        "baseline) or 'thesis-printed' (fcemu fly --law)",
    ),
    "baseline.gain_scale": Axis(
        "float",
        0.0,
        2.0,
        doc="every LQR gain of the law flown times this: each gain setting "
        "gain_<axis>_<term>_pct = round(100 x value) (flown through the EEPROM settings)",
    ),
    **{
        f"settings.{name}": Axis(
            "int",
            GAIN_PCT_MIN,
            GAIN_PCT_MAX,
            doc=f"the gain setting {name}: % of the law's designed gain (after gain_scale)",
        )
        for name in GAIN_FIELDS
    },
    "adaptive.gamma": Axis(
        "float", 0.0, 1e9, doc="gamma of 3.41, 1/s (ada_gamma_q8: 1/256..16; factory 2)"
    ),
    "adaptive.eps": Axis(
        "float", 0.0, 1e9, doc="eps of 3.10, (rad/s)^2 (ada_eps_ru x 32: 32..1,048,544)"
    ),
    "adaptive.lambda_min": Axis("float", 0.0, 1e9, doc="lower clamp of lambda_hat (0..1)"),
    "adaptive.lambda_max": Axis("float", 0.0, 1e9, doc="upper clamp of lambda_hat (1..2)"),
    "adaptive.abandon": Axis("float", 0.0, 1e9, doc="abandonment threshold of 3.42 (0..1)"),
    "disturbance.g": Axis("float", 0.0, 10.0, doc="magnitude of body-acceleration events, g"),
    "disturbance.deg_s2": Axis("float", 0.0, 1000.0, doc="magnitude of angular events, deg/s^2"),
    "disturbance.scale": Axis("float", 0.0, 100.0, doc="every disturbance event times this"),
    "transit.speed_m_s": Axis("float", 0.01, 20.0, doc="lateral transit speed, m/s"),
    "transit.z_m_s": Axis("float", 0.01, 20.0, doc="vertical transit speed, m/s"),
    "fault.rotor": Axis("int", 1, 6, doc="adds a rotor fault: which rotor (1..6)"),
    "fault.effectiveness": Axis("float", 0.0, 1.0, doc="its effectiveness (0 = total loss)"),
    "fault.t_s": Axis("float", 0.0, 1000.0, doc="its time, s after the trial start (default 1)"),
    "fault.total_after_s": Axis("float", 0.0, 1000.0, doc="partial, then total loss after this"),
    **{
        f"plant.{g}": Axis("float", 0.05, 20.0, doc=f"plant {g} times this (not drawn then)")
        for g in GROUPS
    },
}
"""Every axis name a sweep file may use."""

ADAPTIVE_AXES = tuple(a for a in AXES if a.startswith("adaptive."))
SWEEP_KEYS = {
    "scenario", "scenarios", "seed", "seconds", "trial_seconds", "sampling", "samples",
    "timeout_s",
    "plant_variation", "name",
}  # fmt: skip


class SpecError(ValueError):
    """A sweep file that cannot be flown (one line: file, key, why)."""


@dataclass(frozen=True)
class Run:
    """One flight of a sweep: everything needed to fly it again, alone."""

    index: int
    scenario: str
    seed: int
    """Noise seed of the rig."""
    seconds: float | None
    plant_variation_seed: int | None
    uncertainty: dict[str, float]
    params: dict[str, Any]
    """Axis name -> value (only the axes the sweep names)."""
    sweep_seed: int = 0

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able form (what a Dask task carries)."""
        return {
            "index": self.index,
            "scenario": self.scenario,
            "seed": self.seed,
            "seconds": self.seconds,
            "plant_variation_seed": self.plant_variation_seed,
            "uncertainty": dict(self.uncertainty),
            "params": dict(self.params),
            "sweep_seed": self.sweep_seed,
        }

    @staticmethod
    def from_dict(d: dict[str, Any]) -> Run:
        return Run(
            index=int(d["index"]),
            scenario=str(d["scenario"]),
            seed=int(d["seed"]),
            seconds=None if d.get("seconds") is None else float(d["seconds"]),
            plant_variation_seed=(
                None if d.get("plant_variation_seed") is None else int(d["plant_variation_seed"])
            ),
            uncertainty=dict(d.get("uncertainty") or {}),
            params=dict(d.get("params") or {}),
            sweep_seed=int(d.get("sweep_seed", 0)),
        )


@dataclass
class SweepSpec:
    """A validated sweep file (see the module docstring)."""

    path: Path
    text: str
    name: str
    scenarios: tuple[str, ...]
    seed: int = 0
    seconds: float | None = None
    """Emulated seconds per run from reset (boot included), or None."""
    trial_seconds: float | None = None
    """Emulated seconds per run from each scenario's trial start (``fcemu fly
    --seconds``), or None; at most one of ``seconds`` and ``trial_seconds`` is set."""
    sampling: str = "grid"
    samples: int = 1
    timeout_s: float = 1800.0
    plant_variation: bool = True
    uncertainty: dict[str, float] = field(default_factory=lambda: dict(DEFAULT_UNCERTAINTY))
    axes: dict[str, Any] = field(default_factory=dict)
    """Axis -> list of values (grid or random choice), or ("uniform", lo, hi) (random)."""

    @property
    def digest(self) -> str:
        """SHA-256 of the file's text: a results directory belongs to one sweep file."""
        return hashlib.sha256(self.text.encode()).hexdigest()

    def n_runs(self) -> int:
        if self.sampling == "random":
            return self.samples
        combos = 1
        for v in self.axes.values():
            combos *= len(v)
        return len(self.scenarios) * combos * self.samples

    def runs(self) -> list[Run]:
        """Every run, in index order."""
        return [self.run(i) for i in range(self.n_runs())]

    def run(self, i: int) -> Run:
        """Run ``i`` (0 <= i < :meth:`n_runs`)."""
        n = self.n_runs()
        if not 0 <= i < n:
            raise SpecError(f"{self.path}: run index {i} is outside 0..{n - 1}")
        names = sorted(self.axes)
        if self.sampling == "random":
            scenario = self.scenarios[i % len(self.scenarios)]
            rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([self.seed, i, 1])))
            params: dict[str, Any] = {}
            for a in names:
                v = self.axes[a]
                if isinstance(v, tuple):
                    x = float(rng.uniform(v[1], v[2]))
                    params[a] = round(x) if AXES[a].kind == "int" else x
                else:
                    params[a] = v[int(rng.integers(len(v)))]
        else:
            per_scenario = n // len(self.scenarios)
            scenario = self.scenarios[i // per_scenario]
            combo = (i % per_scenario) // self.samples
            params = {}
            for a in reversed(names):  # itertools.product order: the last axis varies fastest
                vals = self.axes[a]
                params[a] = vals[combo % len(vals)]
                combo //= len(vals)
            params = {a: params[a] for a in names}
        seed = int(params.pop("seed")) if "seed" in params else _derived(self.seed, i, 2)
        pv = _derived(self.seed, i, 3) if self.plant_variation else None
        total = self.seconds
        if self.trial_seconds is not None:  # a run carries seconds from reset
            total = SCENARIOS[scenario].trial_start_s + self.trial_seconds
        return Run(i, scenario, seed, total, pv, dict(self.uncertainty), params, self.seed)


def _derived(sweep_seed: int, index: int, stream: int) -> int:
    """A 32-bit seed from (sweep seed, run index, stream): independent of the sweep's size."""
    return int(np.random.SeedSequence([sweep_seed, index, stream]).generate_state(1)[0])


def _err(path: Path, key: str, why: str) -> SpecError:
    return SpecError(f"{path}: {key}: {why}")


def _flatten(table: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in table.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict) and not ({"min", "max"} & set(v)):
            out.update(_flatten(v, name + "."))
        else:
            out[name] = v
    return out


def _check_value(path: Path, name: str, v: Any) -> Any:
    ax = AXES[name]
    key = f"axes.{name}"
    if ax.kind == "str":
        if not isinstance(v, str) or v not in ax.choices:
            raise _err(path, key, f"{v!r} is not one of {', '.join(ax.choices)}")
        return v
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise _err(path, key, f"{v!r} is not a number")
    if ax.kind == "int" and not (isinstance(v, int) or float(v).is_integer()):
        raise _err(path, key, f"{v!r} is not an integer")
    if not (math.isfinite(float(v)) and ax.lo <= float(v) <= ax.hi):
        raise _err(path, key, f"{v!r} is outside {ax.lo:g}..{ax.hi:g}")
    return int(v) if ax.kind == "int" else float(v)


def _axis_values(path: Path, name: str, raw: Any, sampling: str) -> Any:
    key = f"axes.{name}"
    if isinstance(raw, dict):
        extra = set(raw) - {"min", "max", "steps"}
        if extra:
            raise _err(path, key, f"unknown keys {sorted(extra)} (use min, max, steps)")
        if AXES[name].kind == "str":
            raise _err(path, key, "takes a list of names, not a range")
        lo = _check_value(path, name, raw.get("min"))
        hi = _check_value(path, name, raw.get("max"))
        if hi < lo:
            raise _err(path, key, f"max {hi} is below min {lo}")
        if sampling == "random":
            if "steps" in raw:
                raise _err(path, key, "steps is for grid sampling; random draws uniformly")
            return ("uniform", float(lo), float(hi))
        steps = raw.get("steps")
        if not isinstance(steps, int) or isinstance(steps, bool) or steps < 1:
            raise _err(path, key, "a grid range needs steps = a positive integer")
        vals = np.linspace(lo, hi, steps) if steps > 1 else np.array([lo])
        return [_check_value(path, name, float(x)) for x in vals]
    values = raw if isinstance(raw, list) else [raw]
    if not values:
        raise _err(path, key, "an empty list")
    return [_check_value(path, name, v) for v in values]


def _check_applicable(path: Path, name: str, values: Any, scenarios: list[Scenario]) -> None:
    """Refuse axes that mean nothing for one of the scenarios (or that the firmware fixes)."""
    key = f"axes.{name}"
    if name in ADAPTIVE_AXES:
        bounds = (values[1], values[2]) if isinstance(values, tuple) else values
        for v in bounds:
            try:
                adaptive_field_value(name, v)
            except ValueError as exc:
                raise _err(path, key, str(exc)) from None
        return

    def having(pred: Any) -> list[str]:
        return [s.name for s in SCENARIOS.values() if pred(s)]

    for sc in scenarios:
        if name == "disturbance.g":
            pred = lambda s: any(e.kind == "body_acceleration" for e in s.events)  # noqa: E731
        elif name == "disturbance.deg_s2":
            pred = lambda s: any(e.kind == "angular_acceleration" for e in s.events)  # noqa: E731
        elif name == "disturbance.scale":
            pred = lambda s: any(e.kind != "propeller_effectiveness" for e in s.events)  # noqa: E731
        elif name.startswith("transit."):
            pred = lambda s: s.vision is not None and bool(s.vision.waypoints)  # noqa: E731
        else:
            return
        if not pred(sc):
            raise _err(
                path,
                key,
                f"scenario {sc.name!r} has nothing it applies to; it applies to "
                + ", ".join(having(pred)),
            )


def _check_adaptive(path: Path, axes: dict[str, Any], scenarios: list[Scenario]) -> None:
    """Adaptive axes need runs that fly the adaptive law, and (grid) every combination of
    them must be settings the firmware accepts (``firmware.eeprom.validate``)."""
    names = [a for a in axes if a in ADAPTIVE_AXES]
    if not names:
        return
    ctrls = axes.get("controller") or sorted({sc.controller for sc in scenarios})
    if "baseline" in ctrls:
        raise _err(
            path,
            f"axes.{names[0]}",
            "a setting of the adaptive law, but runs fly the baseline law (axes.controller"
            " or a scenario's controller); sweep it with controller adaptive",
        )
    if any(isinstance(axes[a], tuple) for a in names):
        return  # random draws: each run is checked when it is flown
    import itertools

    from firmware import eeprom

    for combo in itertools.product(*(axes[a] for a in names)):
        values = eeprom.defaults(eeprom.CONTROLLER_ADAPTIVE).as_dict()
        values.update(adaptive_settings(dict(zip(names, combo, strict=True))))
        field, reason = eeprom.validate(values)
        if field != eeprom.FIELD_NONE:
            shown = ", ".join(f"{a} = {v:g}" for a, v in zip(names, combo, strict=True))
            raise _err(
                path,
                "axes",
                f"{shown}: the firmware refuses {eeprom.SETTINGS_FIELDS[field]}: {reason}",
            )


def load(path: Path) -> SweepSpec:
    """Read and validate a sweep file (:class:`SpecError` with one line if it is not valid)."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise SpecError(f"cannot read sweep file {path}: {exc.strerror or exc}") from None
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{path}: not valid TOML: {exc}") from None
    return from_dict(doc, path, text)


def from_dict(doc: dict[str, Any], path: Path, text: str | None = None) -> SweepSpec:
    """Validate a parsed sweep file (``text``: its source, for the digest)."""
    text = json.dumps(doc, sort_keys=True) if text is None else text
    unknown = set(doc) - {"sweep", "uncertainty", "axes"}
    if unknown:
        raise _err(path, sorted(unknown)[0], "unknown table (use [sweep], [uncertainty], [axes])")
    sw = doc.get("sweep")
    if not isinstance(sw, dict):
        raise _err(path, "sweep", "missing [sweep] table")
    bad = set(sw) - SWEEP_KEYS
    if bad:
        raise _err(
            path, f"sweep.{sorted(bad)[0]}", f"unknown key; known: {', '.join(sorted(SWEEP_KEYS))}"
        )
    if ("scenario" in sw) == ("scenarios" in sw):
        raise _err(path, "sweep", "give exactly one of scenario = NAME or scenarios = [NAMES]")
    names = sw.get("scenarios", [sw.get("scenario")])
    if isinstance(names, str):
        names = [names]
    if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
        raise _err(path, "sweep.scenarios", "must be a non-empty list of scenario names")
    for n in names:
        if n not in SCENARIOS:
            raise _err(
                path, "sweep.scenarios", f"unknown scenario {n!r}; known: {', '.join(SCENARIOS)}"
            )
    if len(set(names)) != len(names):
        raise _err(path, "sweep.scenarios", "a scenario is named twice")

    def num(key: str, default: Any, lo: float, hi: float, integer: bool = False) -> Any:
        v = sw.get(key, default)
        if v is None:
            return None
        if (
            isinstance(v, bool)
            or not isinstance(v, int | float)
            or (integer and not isinstance(v, int))
        ):
            raise _err(
                path,
                f"sweep.{key}",
                f"must be {'an integer' if integer else 'a number'}, got {v!r}",
            )
        if not (math.isfinite(float(v)) and lo <= v <= hi):
            raise _err(path, f"sweep.{key}", f"{v!r} is outside {lo:g}..{hi:g}")
        return v

    seed = num("seed", 0, 0, 2**32 - 1, integer=True)
    seconds = num("seconds", None, 0.5, 3600.0)
    trial_seconds = num("trial_seconds", None, 0.5, 3600.0)
    if seconds is not None and trial_seconds is not None:
        raise _err(
            path, "sweep.trial_seconds", "give seconds (from reset) or trial_seconds, not both"
        )
    samples = num("samples", 1, 1, 1_000_000, integer=True)
    timeout_s = float(num("timeout_s", 1800.0, 1.0, 86400.0))
    sampling = sw.get("sampling", "grid")
    if sampling not in ("grid", "random"):
        raise _err(path, "sweep.sampling", f"{sampling!r}: use 'grid' or 'random'")
    pv = sw.get("plant_variation", True)
    if not isinstance(pv, bool):
        raise _err(path, "sweep.plant_variation", "must be true or false")
    name = sw.get("name", path.stem)
    if not isinstance(name, str):
        raise _err(path, "sweep.name", "must be a string")

    unc_raw = doc.get("uncertainty", {})
    if not isinstance(unc_raw, dict):
        raise _err(path, "uncertainty", "must be a table of group = half-width")
    uncertainty = dict(DEFAULT_UNCERTAINTY)
    try:
        uncertainty.update(check_uncertainty(unc_raw))
    except VariationError as exc:
        raise _err(path, "uncertainty", str(exc)) from None

    axes_raw = doc.get("axes", {})
    if not isinstance(axes_raw, dict):
        raise _err(path, "axes", "must be a table of axis = values")
    axes: dict[str, Any] = {}
    scenarios = [SCENARIOS[n] for n in names]
    for a, raw in _flatten(axes_raw).items():
        if a not in AXES:
            raise _err(path, f"axes.{a}", f"unknown axis; known: {', '.join(AXES)}")
        vals = _axis_values(path, a, raw, sampling)
        _check_applicable(path, a, vals, scenarios)
        axes[a] = vals
    _check_adaptive(path, axes, scenarios)
    fault_axes = [a for a in axes if a.startswith("fault.")]
    if fault_axes and "fault.rotor" not in axes:
        raise _err(path, f"axes.{fault_axes[0]}", "a fault needs axes.fault.rotor (1..6)")
    for a in axes:  # a plant axis fixes its group: do not also draw it
        if a.startswith("plant."):
            uncertainty[a.split(".", 1)[1]] = 0.0
    spec = SweepSpec(
        path=path, text=text, name=name, scenarios=tuple(names), seed=int(seed),
        seconds=None if seconds is None else float(seconds),
        trial_seconds=None if trial_seconds is None else float(trial_seconds), sampling=sampling,
        samples=int(samples), timeout_s=timeout_s, plant_variation=pv,
        uncertainty=uncertainty, axes=axes,
    )  # fmt: skip
    if spec.n_runs() > 10_000_000:
        raise _err(path, "axes", f"{spec.n_runs()} runs; split the sweep")
    return spec
