"""The laws the FlightCtrl carries: one source (``step.py``), one generated constant set each.

Information: ``firmware/law/step.py`` reads every gain, limit and switch from the
module it imports as ``C``. The design tool generates one such module per law
(``python3 -m firmware.design``, docs/control.md "Two laws"):

==  ==============  ======================================  =================================
id  name            constants                               what flies
==  ==============  ======================================  =================================
0   hexamac         ``firmware/law_constants.py``           discrete LQR at 128 Hz, bias
                                                            feed-forward, tilt compensation
1   thesis          ``law_constants_thesis.py``             tables 6.1 / 6.2 at 128 Hz with
                                                            k_rdot left out (0), the
                                                            thesis's baseline
2   thesis-printed  ``law_constants_thesis_printed.py``     tables 6.1 / 6.2 exactly as
                                                            printed (its yaw loop
                                                            limit-cycles on this plant)
==  ==============  ======================================  =================================

The id is the EEPROM setting ``law`` (``protocol.messages.Settings``) and each
module's ``LAW_ID``. On the AVR the same is done by compiling ``law.c`` once per
header (``firmware/avr/law_constants*.h``); in Python :func:`load_law` executes the
law's source text once more as a private module whose ``C`` is the other constants
module. With the hexamac constants that is the same source and so the same integers as
``firmware.law.step`` (tests/test_thesis_law.py). The private module always runs
interpreted (the compiled build, docs/accel.md, holds the hexamac law only), so a
thesis flight is slower, never different. Each private module has its own gain table
(``set_gains``), built from its own constants at 100 % when it is loaded; the firmware
installs the table of its settings on the module it flies (:func:`step_module`).
"""

from __future__ import annotations

import importlib
import importlib.util
import itertools
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import Any

LAW_HEXAMAC = 0
LAW_THESIS = 1
LAW_THESIS_PRINTED = 2
LAW_NAMES: tuple[str, ...] = ("hexamac", "thesis", "thesis-printed")
"""Name of each law id (``firmware.design.gains.LAWS``, in the same order)."""
GAIN_SETS: tuple[str, ...] = (
    "hexamac 128 Hz LQR",
    "thesis tables 6.1/6.2, k_rdot 0",
    "thesis tables 6.1/6.2 as printed",
)
"""The gain set each law flies, as ``summary.json`` and the figures name it."""
CONSTANTS_MODULES: tuple[str, ...] = (
    "firmware.law_constants",
    "firmware.law_constants_thesis",
    "firmware.law_constants_thesis_printed",
)
"""The generated constants module of each law id."""
LAW_SOURCE = Path(__file__).resolve().parent.joinpath("step.py")
"""The law's source text (this package's ``__init__`` is never compiled, so this is the .py)."""

LawStep = Callable[[Any, Any], tuple[Any, Any]]
LawReset = Callable[..., Any]

_counter = itertools.count()
_loaded: dict[int, tuple[LawStep, LawReset]] = {}
_modules: dict[int, ModuleType] = {}
"""The private module of each :func:`load_law` result, by ``id`` of its ``law_step``."""


def law_name(law_id: int) -> str:
    """The name of law ``law_id`` (``LAW_NAMES``); ``ValueError`` for any other id."""
    if not 0 <= law_id < len(LAW_NAMES):
        raise ValueError(f"law id must be 0..{len(LAW_NAMES) - 1}, got {law_id}")
    return LAW_NAMES[law_id]


def load_law(constants: ModuleType) -> tuple[LawStep, LawReset]:
    """(``law_step``, ``law_reset``) of ``step.py`` executed with ``constants`` as its ``C``.

    ``constants`` must hold every name ``step.py`` reads (a generated constants module,
    or a copy of one with some values replaced, as ``emulator.testbed.sweep.law_variant``
    makes). The module is private: ``firmware.law.step`` is not touched.
    """
    name = f"_hexamac_law_{next(_counter)}"
    spec = importlib.util.spec_from_file_location(name, LAW_SOURCE)
    if spec is None or spec.loader is None:
        raise ImportError(f"cannot load the law source {LAW_SOURCE}")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    mod.C = constants  # type: ignore[attr-defined]
    # its gain table was built from the hexamac constants when the source ran: rebuild it
    # from this law's (every gain as designed)
    mod.set_gains(mod.gains_for([100] * mod.N_GAINS))
    _modules[id(mod.law_step)] = mod
    return mod.law_step, mod.law_reset


def law_functions(law_id: int) -> tuple[LawStep, LawReset]:
    """(``law_step``, ``law_reset``) of law ``law_id``: the hexamac law is
    ``firmware.law.step`` itself (compiled when the build is used), the others are
    :func:`load_law` of their constants module (``CONSTANTS_MODULES``, loaded once)."""
    law_name(law_id)
    if law_id == LAW_HEXAMAC:
        from firmware.law.step import law_reset, law_step

        return law_step, law_reset
    if law_id not in _loaded:
        _loaded[law_id] = load_law(importlib.import_module(CONSTANTS_MODULES[law_id]))
    return _loaded[law_id]


def step_module(law_id: int) -> Any:
    """The module whose ``law_step`` law ``law_id`` flies: ``firmware.law.step`` for
    hexamac, the private module of :func:`law_functions` otherwise. Its ``gains_for``,
    ``set_gains`` and ``gains`` are that law's gain table (``firmware.law.step``)."""
    step, _ = law_functions(law_id)
    if law_id == LAW_HEXAMAC:
        import firmware.law.step as hexamac

        return hexamac
    return _modules[id(step)]


def law_module_for(law_id: int) -> ModuleType:
    """``firmware.law`` for law ``law_id``: the package itself for hexamac; for another law
    a copy of its namespace (records, modes, flags) with that law's ``law_step`` and
    ``law_reset`` (for the tools that take a law module: ``fcemu equiv``, the cost table)."""
    import firmware.law as package

    if law_id == LAW_HEXAMAC:
        law_name(law_id)
        return package
    step, reset = law_functions(law_id)
    mod = ModuleType(f"firmware.law[{law_name(law_id)}]")
    for k, v in vars(package).items():
        if not k.startswith("__"):
            setattr(mod, k, v)
    mod.law_step = step  # type: ignore[attr-defined]
    mod.law_reset = reset  # type: ignore[attr-defined]
    sm = step_module(law_id)
    mod.gains_for = sm.gains_for  # type: ignore[attr-defined]
    mod.set_gains = sm.set_gains  # type: ignore[attr-defined]
    mod.gains = sm.gains  # type: ignore[attr-defined]
    mod.designed_gains = sm.designed_gains  # type: ignore[attr-defined]
    return mod
