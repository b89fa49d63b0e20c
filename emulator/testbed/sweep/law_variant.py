"""A changed integer law: the same ``firmware/law/step.py`` run with replaced constants.

Information: the law reads every gain, clamp and table from the generated module
``firmware.law_constants`` (imported in ``step.py`` as ``C``). A *variant* is a
set of overrides of those constants; :func:`load_variant_law` executes the law's
source text once more as a private module (not ``firmware.law.step`` itself, which
may be the compiled build) and binds its ``C`` to a copy of the nominal constants
with the overrides applied. Nothing in ``firmware/`` is edited or rebuilt, and
with no overrides the variant is the same source and so gives the same integers.

Where the overrides come from:

* ``--law-variant NAME`` (:func:`named_overrides`): ``nominal`` (none), ``thesis`` or
  ``thesis-printed`` (that law of ``firmware.law.laws``, e.g.
  ``firmware/law_constants_thesis.py``: what differs from the nominal constants) or
  ``gain-scale=S``: every LQR gain (``K_<axis>_<term>``, tables 6.1 / 6.2) times
  ``S``, re-quantised with the design tool's own ``qk`` (the shift may change);
* ``--constants FILE`` (:func:`overrides_from_file`): a ``.toml`` or ``.json``
  table of ``NAME = integer`` (or a list for a table constant), or a ``.py`` file
  shaped like ``law_constants.py`` (its upper-case names are taken). Every name
  must exist in ``firmware.law_constants`` and keep its kind (int or tuple).

A sweep's gain axes (``baseline.gain_scale``, ``settings.gain_*_pct``) no longer use a
variant: the gains are EEPROM settings the firmware's own law flies (docs/control.md
"Gains as settings"). To fly a constants variant in a closed loop the variant must
replace the firmware's call of ``law_step``: :func:`install_in_firmware` rebinds
``firmware.main.law_step`` (the variant's private module flies its own gain table, its
constants at 100 %; the firmware's gain settings do not reach it). That is only possible when ``firmware.main`` runs
interpreted (the compiled build calls the law directly, bypassing module
globals), so sweep runs with a variant run with ``HEXAMAC_INTERPRETED=1`` in
their own process (:mod:`.execute`); :func:`install_in_firmware` refuses a
compiled ``firmware.main`` rather than silently flying the nominal law.
"""

from __future__ import annotations

import importlib
import json
import re
import tomllib
import types
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from firmware import law_constants
from firmware.design.quantise import qk
from firmware.law.laws import CONSTANTS_MODULES, LAW_NAMES, load_law

Overrides = dict[str, int | tuple[int, ...]]
LawStep = Callable[[Any, Any], tuple[Any, Any]]

GAIN_RE = re.compile(r"^K_[A-Z]+_[A-Z]+$")
"""Names of the LQR gains (not their ``_SHIFT``)."""


class LawVariantError(ValueError):
    """A variant name or constants file that cannot be used (the message says why)."""


def nominal_constants() -> dict[str, int | tuple[int, ...]]:
    """Every upper-case constant of ``firmware.law_constants``."""
    return {k: v for k, v in vars(law_constants).items() if k.isupper()}


def gain_names() -> list[str]:
    """The LQR gains the ``gain-scale`` variant scales."""
    return sorted(k for k in nominal_constants() if GAIN_RE.match(k))


def scaled_gains(scale: float) -> Overrides:
    """Overrides that multiply every LQR gain by ``scale`` (re-quantised by ``qk``)."""
    if not (isinstance(scale, int | float) and 0.0 < float(scale) <= 4.0):
        raise LawVariantError(f"gain scale must be in (0, 4], got {scale!r}")
    consts = nominal_constants()
    out: Overrides = {}
    if float(scale) == 1.0:
        return out
    for name in gain_names():
        k, s = int(consts[name]), int(consts[name + "_SHIFT"])  # type: ignore[arg-type]
        k2, s2 = qk(k / 2**s * float(scale))
        out[name], out[name + "_SHIFT"] = k2, s2
    return out


def law_overrides(law: str) -> Overrides:
    """Law ``law`` of ``firmware.law.laws`` (its generated constants module) as overrides of
    the nominal (hexamac) constants."""
    nominal = nominal_constants()
    mod = importlib.import_module(CONSTANTS_MODULES[LAW_NAMES.index(law)])
    other = {k: v for k, v in vars(mod).items() if k.isupper()}
    return {k: v for k, v in other.items() if nominal.get(k) != v}


def named_overrides(name: str) -> Overrides:
    """The overrides of a named variant: ``nominal``, ``thesis``, ``thesis-printed`` or
    ``gain-scale=S``."""
    if name == "nominal":
        return {}
    if name in LAW_NAMES[1:]:
        return law_overrides(name)
    if name.startswith("gain-scale="):
        try:
            scale = float(name.split("=", 1)[1])
        except ValueError:
            raise LawVariantError(f"law variant {name!r}: the scale is not a number") from None
        return scaled_gains(scale)
    raise LawVariantError(
        f"unknown law variant {name!r}; known: nominal, thesis, thesis-printed, gain-scale=S"
    )


def check_overrides(raw: Mapping[str, Any], where: str = "constants") -> Overrides:
    """Validate names and kinds against ``firmware.law_constants``."""
    consts = nominal_constants()
    out: Overrides = {}
    for name, value in raw.items():
        if name not in consts:
            raise LawVariantError(
                f"{where}: {name!r} is not a constant of firmware/law_constants.py"
            )
        nominal = consts[name]
        if isinstance(nominal, tuple):
            if not isinstance(value, list | tuple) or len(value) != len(nominal):
                raise LawVariantError(f"{where}: {name} must be a list of {len(nominal)} integers")
            if not all(isinstance(v, int) and not isinstance(v, bool) for v in value):
                raise LawVariantError(f"{where}: {name} must hold integers only")
            out[name] = tuple(int(v) for v in value)
        else:
            if not isinstance(value, int) or isinstance(value, bool):
                raise LawVariantError(f"{where}: {name} must be an integer, got {value!r}")
            out[name] = int(value)
    return out


def overrides_from_file(path: Path) -> Overrides:
    """Overrides from a ``.toml``, ``.json`` or ``.py`` constants file (see the module docstring)."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise LawVariantError(f"cannot read constants file {path}: {exc}") from None
    try:
        if path.suffix == ".toml":
            raw: dict[str, Any] = tomllib.loads(text)
        elif path.suffix == ".json":
            raw = json.loads(text)
        elif path.suffix == ".py":
            ns: dict[str, Any] = {}
            exec(compile(text, str(path), "exec"), ns)
            raw = {k: v for k, v in ns.items() if k.isupper()}
        else:
            raise LawVariantError(f"constants file {path}: use .toml, .json or .py")
    except (tomllib.TOMLDecodeError, json.JSONDecodeError, SyntaxError) as exc:
        raise LawVariantError(f"constants file {path}: {exc}") from None
    if not isinstance(raw, dict):
        raise LawVariantError(f"constants file {path}: expected a table of NAME = value")
    nominal = nominal_constants()
    # a full copy of law_constants.py: keep only what differs
    return {k: v for k, v in check_overrides(raw, str(path)).items() if nominal[k] != v}


def load_variant_law(
    overrides: Mapping[str, int | tuple[int, ...]],
) -> tuple[LawStep, Callable[..., Any]]:
    """(``law_step``, ``law_reset``) of the law source with ``overrides`` applied to its constants."""
    checked = check_overrides(dict(overrides))
    consts = types.ModuleType("firmware_law_constants_variant")
    for k, v in nominal_constants().items():
        setattr(consts, k, v)
    for k, v in checked.items():
        setattr(consts, k, v)
    return load_law(consts)


def install_in_firmware(law_step: LawStep, law_reset: Callable[..., Any] | None = None) -> None:
    """Make the firmware call ``law_step`` (and ``law_reset`` at power-up; needs an
    interpreted ``firmware.main``)."""
    from firmware import main as fw_main

    if not str(getattr(fw_main, "__file__", "")).endswith(".py"):
        raise LawVariantError(
            "firmware.main is the compiled build, which calls the law directly; "
            "run with HEXAMAC_INTERPRETED=1 to fly a law variant"
        )
    fw_main.law_step = law_step  # type: ignore[assignment]
    if law_reset is not None:
        fw_main.law_reset = law_reset  # type: ignore[assignment]
