"""Layouts of the control law's inputs, outputs and state (one definition each).

Information: the law is a pure function ``law_step(inputs, state) -> (outputs,
state)`` that exists twice, here and as a C twin under ``firmware/avr/``. Each
record below is declared once, as a dataclass whose fields are annotated with
their C type. From that one declaration follow

* ``FIELDS``: the ``(name, c_type)`` pairs, in declaration order, from which
  the C struct of the twin is generated;
* ``to_bytes`` / ``from_bytes``: the byte image the AVR harness exchanges
  (little endian, packed, in ``FIELDS`` order, exactly the avr-gcc layout of
  the struct since the AVR has no alignment padding);
* the per-frame trace columns (``FIELDS`` names).

``LawGains`` is not exchanged per frame: it is the gain table the law reads (set when
settings are applied). Every field is a plain ``int`` and must lie in the range of its C type;
``to_bytes`` refuses anything else with a ``ValueError`` naming the field.
Units and Q-formats of every field are given in the class docstrings and in
``docs/control.md``.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from dataclasses import dataclass
from operator import attrgetter
from typing import Annotated, Any, ClassVar, TypeVar, dataclass_transform, get_type_hints

C_TYPES: dict[str, tuple[str, int, int]] = {
    "int8_t": ("b", -0x80, 0x7F),
    "uint8_t": ("B", 0, 0xFF),
    "int16_t": ("h", -0x8000, 0x7FFF),
    "uint16_t": ("H", 0, 0xFFFF),
    "int32_t": ("i", -0x8000_0000, 0x7FFF_FFFF),
}
"""C type -> (``struct`` code, minimum, maximum)."""

I8 = Annotated[int, "int8_t"]
U8 = Annotated[int, "uint8_t"]
I16 = Annotated[int, "int16_t"]
U16 = Annotated[int, "uint16_t"]
I32 = Annotated[int, "int32_t"]

_T = TypeVar("_T")


@dataclass_transform()
def law_struct(cls: type[_T]) -> type[_T]:
    """Make ``cls`` a slotted dataclass and derive ``FIELDS`` and its byte codec."""
    hints = get_type_hints(cls, include_extras=True)
    pairs: list[tuple[str, str]] = []
    for name in cls.__annotations__:
        hint = hints[name]
        meta = getattr(hint, "__metadata__", ())
        if not meta or meta[0] not in C_TYPES:
            continue
        pairs.append((name, meta[0]))
    dc: Any = dataclass(slots=True)(cls)
    dc.FIELDS = tuple(pairs)
    names = [name for name, _ in pairs]
    # the field values as a tuple in FIELDS order, in one C call (an attrgetter is no
    # descriptor, so it stays a plain callable as a class attribute)
    if len(names) < 2:
        raise TypeError(f"{cls.__name__}: a law record needs at least two C-typed fields")
    dc._VALUES = attrgetter(*names)
    dc._FORMAT = struct.Struct("<" + "".join(C_TYPES[t][0] for _, t in pairs))
    dc.SIZE = dc._FORMAT.size
    return dc


class _Codec:
    """Byte image and trace helpers shared by the three records."""

    __slots__ = ()
    FIELDS: ClassVar[tuple[tuple[str, str], ...]]
    _VALUES: ClassVar[Callable[[Any], tuple[int, ...]]]
    SIZE: ClassVar[int]
    _FORMAT: ClassVar[struct.Struct]

    def values(self) -> tuple[int, ...]:
        """The field values in ``FIELDS`` order (one trace row)."""
        return self._VALUES(self)

    def check(self) -> None:
        """Raise ``ValueError`` if a field is not an int in the range of its C type."""
        for name, ctype in self.FIELDS:
            value = getattr(self, name)
            _, lo, hi = C_TYPES[ctype]
            if type(value) is not int or not lo <= value <= hi:
                raise ValueError(
                    f"{type(self).__name__}.{name} = {value!r} is not a {ctype} ({lo}..{hi})"
                )

    def to_bytes(self) -> bytes:
        """Little-endian packed image in ``FIELDS`` order (the C struct on the AVR)."""
        self.check()
        return self._FORMAT.pack(*self.values())

    @classmethod
    def from_bytes(cls, data: bytes) -> Any:
        """Inverse of ``to_bytes``; ``ValueError`` if ``data`` is not exactly ``SIZE`` bytes."""
        if len(data) != cls.SIZE:
            raise ValueError(f"{cls.__name__} image is {cls.SIZE} bytes, got {len(data)}")
        return cls(*cls._FORMAT.unpack(data))

    @classmethod
    def columns(cls) -> tuple[str, ...]:
        """Trace column names, in ``FIELDS`` order."""
        return tuple(name for name, _ in cls.FIELDS)

    def copy(self) -> Any:
        """A field-by-field copy."""
        return type(self)(*self._VALUES(self))


@law_struct
class LawInputs(_Codec):
    """What the firmware's sensor and mode steps hand the law, once per 128 Hz frame.

    Sensor sums (main-loop step 3): each is the ring sum minus the calibrated
    neutral on the same scale, so 0 means "as at calibration".

    * ``gyro_roll``, ``gyro_pitch``, ``gyro_yaw``: 12-sample sum minus 12 x
      neutral, ADC counts x 12; 1 LSB = (gyro deg/s per count) / 12, about
      0.814 / 12 = 0.0678 deg/s. Positive = positive body rate p, q, r.
    * ``acc_x``, ``acc_y``: 12-sample sum minus 12 x neutral; 1 LSB = (g per
      count) / 12, about 0.00488 / 12 g. Positive = specific force along +x /
      +y body. Neutral is taken level at rest, where x and y read 0 g.
    * ``acc_z``: the 4-sample ring on the 12-sample scale (sum x 3) minus 12 x
      neutral; 1 LSB = 0.00488 / 12 g as for x and y. Neutral is taken at rest
      (specific force -1 g along z), so this is the deviation from 1 g;
      positive = the body accelerating down (+z).
    * ``pressure``: 12-sample sum of the amplified pressure channel, ADC
      counts x 12 (0..12276). The voltage falls as altitude rises.
    * ``pressure_ground``: the same sum at the ground reference (calibration).
      Altitude above it = (pressure_ground - pressure) x (m per count) / 12.
    * ``battery_mv``: battery voltage, mV.

    Pilot (R/C, mapped from stick microseconds by the firmware):

    * ``stick_roll``, ``stick_pitch``, ``stick_yaw``: -1000..1000 (full
      deflection); positive = roll right, pitch nose up, yaw right (the sense
      of +p, +q, +r).
    * ``stick_throttle``: 0..1000.
    * ``alt_hold``: 1 = altitude-hold switch on.

    Modes (step 4): ``motors_running``, ``in_air`` (0/1).

    Position (vision, or truth as its stand-in):

    * ``pos_valid``: 1 when ``pos_*`` are current and trustworthy; the law
      then holds / flies to the target position.
    * ``pos_n_mm``, ``pos_e_mm``, ``pos_d_mm``: position, NED earth frame, mm.
    * ``target_n_mm``, ``target_e_mm``, ``target_d_mm``: target, NED, mm.
    * ``transit_xy_mm_s``, ``transit_z_mm_s``: transit speeds for the error
      saturation of eq. 2.35, mm/s; 0 = the default of ``law_constants``.

    Hook: ``mixer_select``: 0 = keep the mixing matrix held in the state;
    k = 1..7 = load matrix k of ``law_constants.MIXERS`` (1 nominal, 1 + i =
    propeller i abandoned, eq. 3.42 with that effectiveness zero).
    """

    gyro_roll: I16 = 0
    gyro_pitch: I16 = 0
    gyro_yaw: I16 = 0
    acc_x: I16 = 0
    acc_y: I16 = 0
    acc_z: I16 = 0
    pressure: U16 = 0
    pressure_ground: U16 = 0
    battery_mv: U16 = 0
    stick_roll: I16 = 0
    stick_pitch: I16 = 0
    stick_yaw: I16 = 0
    stick_throttle: I16 = 0
    alt_hold: U8 = 0
    motors_running: U8 = 0
    in_air: U8 = 0
    pos_valid: U8 = 0
    pos_n_mm: I32 = 0
    pos_e_mm: I32 = 0
    pos_d_mm: I32 = 0
    target_n_mm: I32 = 0
    target_e_mm: I32 = 0
    target_d_mm: I32 = 0
    transit_xy_mm_s: U16 = 0
    transit_z_mm_s: U16 = 0
    mixer_select: U8 = 0


@law_struct
class LawOutputs(_Codec):
    """What the law hands back each frame: setpoints and the estimates worth logging.

    * ``motor1`` .. ``motor6``: BL-Ctrl setpoints 0..255 (0 = stopped).
    * ``phi_q12``, ``theta_q12``, ``psi_q12``: attitude estimate, rad, Q12
      (``psi`` relative to the heading at reset, wrapped into +-pi).
    * ``p_q12``, ``q_q12``, ``r_q12``: body-rate estimates, rad/s, Q12.
    * ``pdot_q8``, ``qdot_q8``, ``rdot_q8``: angular-acceleration estimates,
      rad/s^2, Q8 (``rdot_q8``: the rotor-torque part, without the rotors'
      spin-up reaction; see docs/control.md).
    * ``alt_mm``: altitude estimate above the ground reference (up positive), mm.
    * ``climb_mm_s``: vertical speed estimate (up positive), mm/s.
    * ``vel_n_mm_s``, ``vel_e_mm_s``: horizontal velocity estimates, mm/s.
    * ``cmd_az_q8``: commanded specific force along z (m/s^2, Q8; -g in hover).
    * ``cmd_pdot_q8``, ``cmd_qdot_q8``, ``cmd_rdot_q8``: commanded angular
      accelerations, rad/s^2, Q8 (the inputs of the mixer).
    * ``int_roll``, ``int_pitch``, ``int_yaw``, ``int_z``: integrator values
      as fed to the gains (see the state), saturated to int16.
    * ``mode``: 0 off, 1 on ground (motors running), 2 attitude, 3 altitude
      hold, 4 position.
    * ``flags``: bit 0 mixer range exceeded (attitude clipped), bit 1 a motor
      at its upper limit, bit 2 a motor held at idle, bit 3 an error saturated.
    """

    motor1: U8 = 0
    motor2: U8 = 0
    motor3: U8 = 0
    motor4: U8 = 0
    motor5: U8 = 0
    motor6: U8 = 0
    phi_q12: I16 = 0
    theta_q12: I16 = 0
    psi_q12: I16 = 0
    p_q12: I16 = 0
    q_q12: I16 = 0
    r_q12: I16 = 0
    pdot_q8: I16 = 0
    qdot_q8: I16 = 0
    rdot_q8: I16 = 0
    alt_mm: I16 = 0
    climb_mm_s: I16 = 0
    vel_n_mm_s: I16 = 0
    vel_e_mm_s: I16 = 0
    cmd_az_q8: I16 = 0
    cmd_pdot_q8: I16 = 0
    cmd_qdot_q8: I16 = 0
    cmd_rdot_q8: I16 = 0
    int_roll: I16 = 0
    int_pitch: I16 = 0
    int_yaw: I16 = 0
    int_z: I16 = 0
    mode: U8 = 0
    flags: U8 = 0
    w2_q4_1: I32 = 0
    w2_q4_2: I32 = 0
    w2_q4_3: I32 = 0
    w2_q4_4: I32 = 0
    w2_q4_5: I32 = 0
    w2_q4_6: I32 = 0


@law_struct
class LawState(_Codec):
    """Everything the law remembers between frames (the C twin's static struct).

    * ``phi_q19``, ``theta_q19``: attitude integrators, rad, Q19 (one frame
      of a Q12 rate adds the rate itself: 2**19 / 2**12 / 128 Hz = 1).
    * ``psi_q19``: heading since reset, rad, Q19, kept within +-pi.
    * ``psi_ref_q19``: heading reference, rad, Q19, kept within +-pi.
    * ``pdot_q8`` / ``p_q12`` (and q, r): per-axis Kalman observer states,
      rad/s^2 Q8 and rad/s Q12.
    * ``int_roll_q19``, ``int_pitch_q19``, ``int_yaw_q19``: integrals of the
      attitude errors, rad*s, Q19 (each frame adds the Q12 error).
    * ``z_q7``: altitude observer, position down, mm, Q7 (one frame of a
      mm/s speed adds the speed itself: 2**7 / 128 Hz = 1).
    * ``w_q4``: vertical speed (down positive), mm/s, Q4 (kept within +-32767 mm/s).
    * ``abias_q16``: observer's vertical acceleration bias, m/s^2, Q16.
    * ``z_ref_q7``: altitude target in altitude hold, mm down, Q7.
    * ``int_z_q7``: integral of the altitude error, mm*s, Q7.
    * ``xn_q7``, ``xe_q7``: horizontal position observers, mm, Q7 (NED).
    * ``vn_q4``, ``ve_q4``: horizontal velocity observers, mm/s, Q4 (NED, within +-32767 mm/s).
    * ``bn_q16``, ``be_q16``: horizontal observers' acceleration bias, m/s^2, Q16.
    * ``int_n_q7``, ``int_e_q7``: integrals of the position errors, mm*s, Q7.
    * ``cmd_az_q8``, ``cmd_pdot_q8``, ``cmd_qdot_q8``, ``cmd_rdot_q8``: the
      previous frame's commands (the observers' model input).
    * ``mode``: the previous frame's mode (see ``LawOutputs``), for bumpless
      entry into altitude hold.
    * ``pos_src``: 1 if the previous frame had a valid position (the altitude
      and position observers re-initialise when the source changes).
    * ``mix_<i>_<j>``: the mixing matrix, row i = propeller 1..6, column j =
      (a_z, pdot, qdot, rdot); propeller speed squared, Q4 (rad/s)^2, per
      Q8 command, scaled by 2**-``MIX_SHIFT`` (``law_constants``). Part of
      the state so that reconfiguration (eq. 3.42) can replace it.
    """

    phi_q19: I32 = 0
    theta_q19: I32 = 0
    psi_q19: I32 = 0
    psi_ref_q19: I32 = 0
    pdot_q8: I16 = 0
    p_q12: I16 = 0
    qdot_q8: I16 = 0
    q_q12: I16 = 0
    rdot_q8: I16 = 0
    r_q12: I16 = 0
    int_roll_q19: I32 = 0
    int_pitch_q19: I32 = 0
    int_yaw_q19: I32 = 0
    z_q7: I32 = 0
    w_q4: I32 = 0
    abias_q16: I32 = 0
    z_ref_q7: I32 = 0
    int_z_q7: I32 = 0
    xn_q7: I32 = 0
    xe_q7: I32 = 0
    vn_q4: I32 = 0
    ve_q4: I32 = 0
    bn_q16: I32 = 0
    be_q16: I32 = 0
    int_n_q7: I32 = 0
    int_e_q7: I32 = 0
    cmd_az_q8: I16 = 0
    cmd_pdot_q8: I16 = 0
    cmd_qdot_q8: I16 = 0
    cmd_rdot_q8: I16 = 0
    mode: U8 = 0
    pos_src: U8 = 0
    mix_1_0: I16 = 0
    mix_1_1: I16 = 0
    mix_1_2: I16 = 0
    mix_1_3: I16 = 0
    mix_2_0: I16 = 0
    mix_2_1: I16 = 0
    mix_2_2: I16 = 0
    mix_2_3: I16 = 0
    mix_3_0: I16 = 0
    mix_3_1: I16 = 0
    mix_3_2: I16 = 0
    mix_3_3: I16 = 0
    mix_4_0: I16 = 0
    mix_4_1: I16 = 0
    mix_4_2: I16 = 0
    mix_4_3: I16 = 0
    mix_5_0: I16 = 0
    mix_5_1: I16 = 0
    mix_5_2: I16 = 0
    mix_5_3: I16 = 0
    mix_6_0: I16 = 0
    mix_6_1: I16 = 0
    mix_6_2: I16 = 0
    mix_6_3: I16 = 0


@law_struct
class LawGains(_Codec):
    """The law's state-feedback gains as it flies them: the RAM table the firmware owns.

    One int16 mantissa per gain ``K_<AXIS>_<TERM>`` of the law's generated constants
    (``firmware/law_constants*.py``; ``protocol.messages.LAW_GAINS`` lists them in this
    order), used as ``mulsr(x, k, K_<AXIS>_<TERM>_SHIFT)``: the shift stays the designed
    one, so a field has the Q-format of its constant (docs/control.md). The firmware
    fills it when settings are applied (boot, an accepted 's'), never in the 128 Hz
    frame: ``k = (K * pct) / 100`` with C's truncating division
    (``firmware.law.step.gains_for``; the C twin's ``law_set_gains``). Every designed
    ``|K| < 16384`` (tests/test_law_gains.py), so ``|k| <= 2 |K| < 32768`` fits int16 for
    every pct 0..200.
    """

    k_roll_acc: I16 = 0
    k_roll_rate: I16 = 0
    k_roll_angle: I16 = 0
    k_roll_int: I16 = 0
    k_pitch_acc: I16 = 0
    k_pitch_rate: I16 = 0
    k_pitch_angle: I16 = 0
    k_pitch_int: I16 = 0
    k_yaw_acc: I16 = 0
    k_yaw_rate: I16 = 0
    k_yaw_angle: I16 = 0
    k_yaw_int: I16 = 0
    k_east_acc: I16 = 0
    k_east_rate: I16 = 0
    k_east_angle: I16 = 0
    k_east_vel: I16 = 0
    k_east_pos: I16 = 0
    k_east_int: I16 = 0
    k_north_acc: I16 = 0
    k_north_rate: I16 = 0
    k_north_angle: I16 = 0
    k_north_vel: I16 = 0
    k_north_pos: I16 = 0
    k_north_int: I16 = 0
    k_alt_vel: I16 = 0
    k_alt_pos: I16 = 0
    k_alt_int: I16 = 0


__all__ = ["C_TYPES", "LawGains", "LawInputs", "LawOutputs", "LawState", "law_struct"]
