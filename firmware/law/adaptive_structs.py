"""Layouts of the adaptive law's inputs, outputs and state (chapter 3, issue 16), and of
its FlightCtrl glue (``FtcInputs``, ``FtcState``: ``firmware/law/ftc.py``).

Information: a separate unit from the LQG law (``firmware/law/structs.py``), declared
with the same ``law_struct`` machinery, so each record has ``FIELDS`` (from which
``firmware/design/adaptive_constants.py`` generates the C structs of
``firmware/avr/adaptive_constants.h``), a packed little-endian byte image for the AVR
harness and trace columns. Arrays are flattened into numbered fields (rotor
``1..6``, as the LQG law's ``mix_<i>_<j>``). Units and Q-formats: the class
docstrings and docs/control.md ("The adaptive law: integer port").
"""

from __future__ import annotations

from firmware.law.structs import I16, I32, U8, U16, _Codec, law_struct


@law_struct
class AdaptiveInputs(_Codec):
    """What the main loop hands the adaptive law each 128 Hz frame (after ``law_step``).

    Measured rates (THESIS_GAPS 1.6.1), in the law's Q8 formats, *unfiltered* (the
    unit low-passes the error itself, so that the measurement and the model see
    the same filter):

    * ``wdot_q8``: body-z specific force, m/s^2, Q8 (about ``-G_Q8`` = -2511 in a
      hover: the accelerometer's z axis, thrust up is negative z).
    * ``pdot_q8``, ``qdot_q8``, ``rdot_q8``: body angular accelerations, rad/s^2, Q8.

    Command (THESIS_GAPS 1.6.2):

    * ``u_q4_1`` .. ``u_q4_6``: the rotor speed squared the law commanded this frame
      (``law_step``'s ``w2`` after attitude priority and clamps), (rad/s)^2, Q4,
      >= 0 (0 = rotor not running), except for a reversible rotor mixed signed by the
      glue (NOT THE HARDWARE, ``firmware.law.ftc``): there ``omega |omega|``, negative
      in reverse. The unit forms ``r_i = lambda_hat_i u_i`` (3.4).

    Gating (0/1 each): ``armed`` (motors running; 0 resets every estimate to 1),
    ``in_air``, ``enabled`` (the adaptive switch), ``saturated`` (the mixer clipped:
    ``LawOutputs.flags & 7`` non-zero). Adaptation runs only when armed, in the air,
    enabled and not saturated.
    """

    wdot_q8: I16 = 0
    pdot_q8: I16 = 0
    qdot_q8: I16 = 0
    rdot_q8: I16 = 0
    u_q4_1: I32 = 0
    u_q4_2: I32 = 0
    u_q4_3: I32 = 0
    u_q4_4: I32 = 0
    u_q4_5: I32 = 0
    u_q4_6: I32 = 0
    armed: U8 = 0
    in_air: U8 = 0
    enabled: U8 = 0
    saturated: U8 = 0


@law_struct
class AdaptiveState(_Codec):
    """Everything the adaptive law carries between frames.

    * ``lam_q16_1`` .. ``lam_q16_6``: effectiveness estimates lambda_hat, Q16
      (65536 = 1), clamped to ``[LAMBDA_MIN_Q16, LAMBDA_MAX_Q16]``.
    * ``ulag_1`` .. ``ulag_6``: the commanded rotor speed squared (clamped to
      ``-ADA_R_MAX .. ADA_R_MAX``, negative only for a reversing rotor) through the first-order motor lag (2.17, tau of
      ``plant.params``), i.e. what the rotors deliver: RU = 32 (rad/s)^2 per LSB
      (``u_q4 >> 9``), int16. Rounding leaves the lag within ``0.5 / alpha`` (3 RU,
      0.05 % of the hover value) of a constant command (docs/control.md).
    * ``err_w_q12``, ``err_p_q12``, ``err_q_q12``, ``err_r_q12``: measured rate minus
      the model ``E diag(lambda_hat) ulag``, through the measurement low-pass
      (``meas_filter_tau_s``), m/s^2 and rad/s^2, Q12.
    * ``frame``: position in the schedule, 0 .. ``MIXER_PERIOD - 1`` (16): ``frame & 3``
      is the slot (0 h(e), 1 3.41, 2 and 3 a mixer stage), ``2 (frame >> 2) + slot - 2``
      the mixer stage 0..7.
    * ``he_k``, ``he_uk``, ``he_un``: the latest h(e) (slot 0): rotor 0..5 and its
      contributions in RU, used by the next 3.41 (slot 1) and output every frame.
    * ``solve_ok``: 1 while the recomputation in progress is valid (0 after a
      pivot below ``PIVOT_MIN_Q24``: that round publishes nothing).
    * ``snap_q14_1`` .. ``snap_q14_6``: the estimates (Q14) the recomputation in
      progress uses; 0 = abandoned (below ``ABANDON_Q14``).
    * ``n_<a><b>`` (``a <= b``, 0..3): the symmetric 4x4 work matrix, Q24: first
      ``N2 = E2 diag(snap^2) E2^T`` (``E2 = 2 E / diag(row scale)``), swept in place
      one pivot per frame into ``-N2^-1``.
    * ``g_<a>_<j>``: ``N2^-1`` times the column constants of the mixer format,
      in mixer LSB x 16.
    * ``next_<i>_<j>``: the mixer being assembled (format of ``LawState.mix_*``).
    * ``mix_<i>_<j>``: the published mixer 3.42, rotor i = 1..6, column j = (a_z,
      pdot, qdot, rdot), exactly ``LawState.mix_<i>_<j>``'s format: speed^2 Q4 per
      Q8 command, x 2**``MIX_SHIFT_j``.
    * ``abandoned``: the published mixer's abandoned rotors, bit i-1 = rotor i.
    * ``clip``: 1 if an entry of the mixer being assembled was saturated to int16.
    * ``react``: the last frame's change of the lagged commands weighted by E's rdot
      row, ``sum_i E2[3][i] (ulag_i(t) - ulag_i(t-1))`` (RU, ``|react| < 2**17``): the
      rotors' spin-up reaction of the next frame's rdot model (docs/control.md "The
      rotors' spin-up reaction in the yaw model").
    """

    lam_q16_1: I32 = 0
    lam_q16_2: I32 = 0
    lam_q16_3: I32 = 0
    lam_q16_4: I32 = 0
    lam_q16_5: I32 = 0
    lam_q16_6: I32 = 0
    ulag_1: I16 = 0
    ulag_2: I16 = 0
    ulag_3: I16 = 0
    ulag_4: I16 = 0
    ulag_5: I16 = 0
    ulag_6: I16 = 0
    err_w_q12: I32 = 0
    err_p_q12: I32 = 0
    err_q_q12: I32 = 0
    err_r_q12: I32 = 0
    frame: U8 = 0
    he_k: U8 = 0
    he_uk: I16 = 0
    he_un: I16 = 0
    solve_ok: U8 = 0
    snap_q14_1: I16 = 0
    snap_q14_2: I16 = 0
    snap_q14_3: I16 = 0
    snap_q14_4: I16 = 0
    snap_q14_5: I16 = 0
    snap_q14_6: I16 = 0
    n_00: I32 = 0
    n_01: I32 = 0
    n_02: I32 = 0
    n_03: I32 = 0
    n_11: I32 = 0
    n_12: I32 = 0
    n_13: I32 = 0
    n_22: I32 = 0
    n_23: I32 = 0
    n_33: I32 = 0
    g_0_0: I32 = 0
    g_0_1: I32 = 0
    g_0_2: I32 = 0
    g_0_3: I32 = 0
    g_1_0: I32 = 0
    g_1_1: I32 = 0
    g_1_2: I32 = 0
    g_1_3: I32 = 0
    g_2_0: I32 = 0
    g_2_1: I32 = 0
    g_2_2: I32 = 0
    g_2_3: I32 = 0
    g_3_0: I32 = 0
    g_3_1: I32 = 0
    g_3_2: I32 = 0
    g_3_3: I32 = 0
    next_1_0: I16 = 0
    next_1_1: I16 = 0
    next_1_2: I16 = 0
    next_1_3: I16 = 0
    next_2_0: I16 = 0
    next_2_1: I16 = 0
    next_2_2: I16 = 0
    next_2_3: I16 = 0
    next_3_0: I16 = 0
    next_3_1: I16 = 0
    next_3_2: I16 = 0
    next_3_3: I16 = 0
    next_4_0: I16 = 0
    next_4_1: I16 = 0
    next_4_2: I16 = 0
    next_4_3: I16 = 0
    next_5_0: I16 = 0
    next_5_1: I16 = 0
    next_5_2: I16 = 0
    next_5_3: I16 = 0
    next_6_0: I16 = 0
    next_6_1: I16 = 0
    next_6_2: I16 = 0
    next_6_3: I16 = 0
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
    abandoned: U8 = 0
    clip: U8 = 0
    react: I32 = 0


@law_struct
class AdaptiveOutputs(_Codec):
    """What the adaptive law hands back each frame.

    * ``lam_q14_1`` .. ``lam_q14_6``: lambda_hat, Q14 (16384 = 1; telemetry).
    * ``rotor``: the rotor h(e) (3.40) chose as the deviant one, 1..6 (0 when not
      armed). h(e) runs every ``ADAPT_PERIOD`` = 4 frames (slot 0 of the schedule);
      in between this is its latest choice, at most 3 frames old.
    * ``e_uk``, ``e_un``: its error contributions (the chosen rotor's own and the
      other five's), (rad/s)^2 in units of 32 (``ADA_U_SHIFT``: ``u_q4 >> 9``), of
      the same h(e).
    * ``mix_<i>_<j>``: the reconfigured mixer 3.42 ``(E Lambda_hat)^+``, the format
      of ``LawState.mix_<i>_<j>``; the main loop copies these 24 fields into the
      law state each frame (see docs/control.md). Nominal ``MIXERS[0]`` when not
      armed.
    * ``abandoned``: bit i-1 set = rotor i abandoned (its row is exactly 0).
    * ``flags``: ``AFLAG_*`` bits: 1 adapted this frame, 2 a new mixer published,
      4 the last recomputation was singular (mixer kept), 8 a mixer entry was
      saturated to int16, 16 an estimate hit its clamp.
    """

    lam_q14_1: I16 = 0
    lam_q14_2: I16 = 0
    lam_q14_3: I16 = 0
    lam_q14_4: I16 = 0
    lam_q14_5: I16 = 0
    lam_q14_6: I16 = 0
    rotor: U8 = 0
    e_uk: I16 = 0
    e_un: I16 = 0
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
    abandoned: U8 = 0
    flags: U8 = 0


@law_struct
class FtcInputs(_Codec):
    """What the FlightCtrl's glue (``firmware.law.ftc.ftc_frame``) reads each frame.

    Sensor sums, exactly ``LawInputs``'s (ring sum minus neutral, ``firmware/law/structs.py``):

    * ``gyro_roll``, ``gyro_pitch``, ``gyro_yaw``: 12-sample gyro sums minus neutral,
      ADC counts x 12 (scaled to rad/s Q12 as ``law_step`` scales them);
    * ``acc_z``: the z accelerometer sum minus neutral (12-sample scale), 0 = -1 g.

    This frame's ``law_step`` outputs:

    * ``law_flags``: ``LawOutputs.flags`` (bits 0-2: the mixer saturated);
    * ``w2_q4_1`` .. ``w2_q4_6``: ``LawOutputs.w2_q4_*``, the commanded rotor speed
      squared, (rad/s)^2 Q4.

    Gates and the R/C switch (0 false, any other value true, as C's ``!= 0``):

    * ``armed``: motors starting or running; ``in_air``: ``Modes.in_air``;
    * ``rc_ok``: the R/C signal is good; ``ch_adaptive``: the settings' switch
      channel (``CH_NONE`` = 255: none); ``stick``: that channel's stick value as the
      main loop read it, -1000..1000 (0 when R/C is lost or no channel is set).

    The reversible rotor (NOT THE HARDWARE; docs/control.md "Signed commands for a
    reversible rotor"):

    * ``rev_rotor``: the build option ``BuildOptions.reversible_rotor``, the rotor
      1..6 whose BL-Ctrl takes the direction marker; any other value: none (the
      hardware);
    * ``cmd_az_q8`` .. ``cmd_rdot_q8``: this frame's ``LawOutputs.cmd_*`` (the mixer's
      inputs, Q8), which the glue mixes into that rotor's signed command;
    * ``battery_mv``: ``LawInputs.battery_mv`` (the setpoint map's compensation).
    """

    gyro_roll: I16 = 0
    gyro_pitch: I16 = 0
    gyro_yaw: I16 = 0
    acc_z: I16 = 0
    law_flags: U8 = 0
    w2_q4_1: I32 = 0
    w2_q4_2: I32 = 0
    w2_q4_3: I32 = 0
    w2_q4_4: I32 = 0
    w2_q4_5: I32 = 0
    w2_q4_6: I32 = 0
    armed: U8 = 0
    in_air: U8 = 0
    rc_ok: U8 = 0
    ch_adaptive: U8 = 0
    stick: I16 = 0
    rev_rotor: U8 = 0
    cmd_az_q8: I16 = 0
    cmd_pdot_q8: I16 = 0
    cmd_qdot_q8: I16 = 0
    cmd_rdot_q8: I16 = 0
    battery_mv: U16 = 0


@law_struct
class FtcState(_Codec):
    """What the FlightCtrl's glue carries between frames.

    * ``rate_p_q12``, ``rate_q_q12``, ``rate_r_q12``: last frame's gyro rates, rad/s
      Q12 (the backward difference's previous value; 0 at power-up);
    * ``serial_on``: the serial switch ('f' adapt, power-up and 's': ``ada_enable``),
      0 off, else on (the glue writes 0/1);
    * ``rc_on``: the R/C switch's last state while the signal was good (1 at power-up);
    * ``status``: ``STATE_*`` bits of the last frame (the 'F' message's ``state``).

    The reversible rotor (NOT THE HARDWARE), all 0 while it is not mixed signed:

    * ``rev_on``: 1 while the glue mixes rotor ``rev_rotor`` signed (decided by
      ``ftc_publish`` for the next frame; the law state then has that rotor's row 0);
    * ``rev_rotor``: the ``FtcInputs.rev_rotor`` of the last frame;
    * ``rev_m0`` .. ``rev_m3``: that rotor's row of the published mixer 3.42
      (``LawState.mix_<i>_<j>`` format), which ``law_step`` does not see;
    * ``rev_sp``: the frame's setpoint magnitude for it, 0..255; ``rev_dir``: 1 reverse,
      0 forward (the direction marker the firmware sends); ``rev_sat``: 1 when its
      command was clipped (at +-``WSQ_MAX_Q4`` or setpoint 255).
    """

    rate_p_q12: I16 = 0
    rate_q_q12: I16 = 0
    rate_r_q12: I16 = 0
    serial_on: U8 = 1
    rc_on: U8 = 1
    status: U8 = 0
    rev_on: U8 = 0
    rev_rotor: U8 = 0
    rev_m0: I16 = 0
    rev_m1: I16 = 0
    rev_m2: I16 = 0
    rev_m3: I16 = 0
    rev_sp: U8 = 0
    rev_dir: U8 = 0
    rev_sat: U8 = 0


@law_struct
class AdaptiveTable(_Codec):
    """The adaptive law's RAM parameter table: the five live settings in the unit's formats.

    Set by ``firmware.law.adaptive.adaptive_table`` (C twin ``adaptive_set_table`` in
    ``firmware/avr/adaptive.c``) from the settings block when settings are applied (boot
    and an accepted 's', motors stopped), never in the 128 Hz path; ``adaptive_step``
    reads it. With the factory settings every field equals the generated constant named
    beside it (``firmware/adaptive_constants.py``), so the unit computes what it did when
    these were compile-time constants. Derivation and rounding: ``adaptive_table``.

    * ``tg``, ``tg_shift``: T gamma of one 3.41 update (``ADAPT_PERIOD`` = 4 frames),
      from Q14 products to the Q16 estimates: ``tg / 2**tg_shift = 4 T gamma``;
      ``tg`` in 8192..16383, ``tg_shift`` 12..24 (``TG``, ``TG_SHIFT``: 8192, 15 for
      gamma = 2/s).
    * ``eps_ru``: eps of 3.10 in RU = 32 (rad/s)^2, 1..32767 (``EPS_RU``).
    * ``inv_eps_q14``, ``inv_eps_shift``: ``2**14 / eps_ru`` as ``inv_eps_q14 /
      2**inv_eps_shift`` (``INV_EPS_Q14``, ``INV_EPS_Q14_SHIFT``: 12729, 9).
    * ``lambda_min_q16``, ``lambda_max_q16``: the clamps of lambda_hat, Q16
      (``LAMBDA_MIN_Q16``, ``LAMBDA_MAX_Q16``: 0, 98304).
    * ``abandon_q14``: lambda_hat (Q14) below this: the rotor is abandoned in 3.42
      (``ABANDON_Q14``: 1638).
    * ``tg_round``, ``inv_eps_round``: the rounding terms ``2**(shift - 1)`` of the two
      products (0 for a shift of 0), so the C twin adds them instead of forming a
      variable 32-bit shift in the frame (the Python's ``mulsr`` forms its own).
    """

    tg: I16 = 0
    tg_shift: U8 = 0
    eps_ru: I16 = 0
    inv_eps_q14: I16 = 0
    inv_eps_shift: U8 = 0
    lambda_min_q16: I32 = 0
    lambda_max_q16: I32 = 0
    abandon_q14: I16 = 0
    tg_round: I32 = 0
    inv_eps_round: I32 = 0


__all__ = [
    "AdaptiveInputs",
    "AdaptiveOutputs",
    "AdaptiveState",
    "AdaptiveTable",
    "FtcInputs",
    "FtcState",
]
