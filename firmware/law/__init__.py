"""The integer-only state estimation and control law (main-loop steps 5 and 6).

``law_step(inputs, state) -> (outputs, new_state)`` is a pure function of
plain integers with C semantics (``firmware.cint``); ``law_reset()`` gives the
state at power-up. The law reads its 27 state-feedback gains from the table
``set_gains`` installs (``LawGains``, computed by ``gains_for`` from the settings'
percentages; every percentage 100 = the designed gains). The records are declared once in ``firmware.law.structs``;
the frame itself is ``firmware.law.step``. See ``docs/control.md`` for every
signal's unit, Q-format and saturation.
"""

from __future__ import annotations

from firmware.law.step import (
    FLAG_ERR_SAT,
    FLAG_IDLE,
    FLAG_RANGE,
    FLAG_TOP,
    MODE_ALT_HOLD,
    MODE_ATTITUDE,
    MODE_GROUND,
    MODE_OFF,
    MODE_POSITION,
    N_GAINS,
    designed_gains,
    gains,
    gains_for,
    law_reset,
    law_step,
    set_gains,
)
from firmware.law.structs import LawGains, LawInputs, LawOutputs, LawState

__all__ = [
    "FLAG_ERR_SAT",
    "FLAG_IDLE",
    "FLAG_RANGE",
    "FLAG_TOP",
    "MODE_ALT_HOLD",
    "MODE_ATTITUDE",
    "MODE_GROUND",
    "MODE_OFF",
    "MODE_POSITION",
    "N_GAINS",
    "LawGains",
    "LawInputs",
    "LawOutputs",
    "LawState",
    "designed_gains",
    "gains",
    "gains_for",
    "law_reset",
    "law_step",
    "set_gains",
]
