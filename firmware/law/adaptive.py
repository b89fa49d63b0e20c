"""The failure-tolerant adaptive law of chapter 3 (3.9/3.10, 3.40/3.41, 3.42), integer only.

Information
-----------
A separate unit from the LQG law (``firmware/law/step.py``, unchanged), written to
port line by line to C (``firmware/avr/adaptive.c``). Its float reference is
``firmware/design/adaptive.py``; its constants are generated into
``firmware/adaptive_constants.py`` by ``firmware/design/adaptive_constants.py`` from
``AdaptiveParams``. Entry point::

    tab = adaptive_table(gamma_q8, eps_ru, lambda_min_q14, lambda_max_q14, abandon_q14)
    out, st = adaptive_step(inp, st, tab)      # once per 128 Hz frame, after law_step

``tab`` is the RAM parameter table (:class:`AdaptiveTable`): gamma, eps, the clamps and
the abandonment threshold are live settings (``protocol.messages.Settings``), converted
by :func:`adaptive_table` once when settings are applied (boot, an accepted 's'), never
in the 128 Hz path. :func:`factory_table` is the table of the factory settings, equal
field by field to the generated constants of the design (``AdaptiveParams``).

The main loop (not wired yet; docs/control.md "The adaptive law: integer port")
fills ``AdaptiveInputs`` from the law's commanded rotor speeds squared and the
measured rates, and copies ``out.mix_<i>_<j>`` into ``LawState.mix_<i>_<j>`` for the
next frame's ``law_step`` (the same format), which replaces the mixer hook.

One frame:

1. not armed: everything back to the power-up state (every estimate 1, nominal mixer);
2. ``r_i = lambda_hat_i ulag_i`` (3.4) in RU = 32 (rad/s)^2, ``ulag`` the command
   through the motor lag (int16 state in RU; signed, for a reversing rotor);
3. model prediction ``E r`` (Q12) from the integer ``E2 = 2 E / D``, with ``r`` formed
   from the command *through the motor lag* (2.17: what the rotors deliver; the
   estimate itself does not lag), and in the rdot row the rotors' spin-up reaction,
   ``tau_r d/dt (E_r ulag)`` from the last frame's lag change (``REACT``; not in the
   thesis's E, see docs/control.md); the measured rate minus that prediction passes the
   measurement low-pass, so model and measurement see the same filters (THESIS_GAPS
   1.6.2) and the lag does not read as lost effectiveness;
Steps 2 and 3 run every frame; the rest by the slot ``frame & 3`` of a 16-frame
schedule (``MIXER_PERIOD``), so that no frame carries more than one of them (the
AVR's cycle budget, docs/control.md):

4. slot 0 (32 Hz): h(e) (3.40) in closed form (THESIS_GAPS 1.4.2): ``x_a = e_a / D_a``, ``s = e_w /
   E_w``, for candidate k the usable attitude rows give ``d_a = x_a / E_bar_ak``;
   variance of the pairwise solutions ``= 26/36 var(d)``, the smallest wins, a tie
   (always between opposite rotors, whose ``d`` are computed as exact negatives) goes
   to the smallest ``|e_un| = |s - mean d| / 6``; held in the state for the next
   3.41 and output until the next h(e);
5. slot 1 (32 Hz, ``T`` = 4 frames in ``TG``): 3.41 forward Euler with the held h(e), gated (armed, in the air, enabled, mixer not saturated):
   ``lambda_hat_i += T gamma lambda_hat_i e_u,i g(r_i, eps)`` with the protected
   inverse 3.10 through ``firmware.cint.recip_norm``, clamped to
   ``[LAMBDA_MIN, LAMBDA_MAX]``;
6. slots 2 and 3: one stage of the mixer 3.42 each, stage ``2 (frame >> 2) + slot - 2``,
   eight stages per ``MIXER_PERIOD`` = 16 frames (8 Hz):
   stage 0 snapshots the estimates (below ``ABANDON`` -> 0, abandoned) and builds
   ``N2 = E2 diag(lambda^2) E2^T`` (adds only); stages 1-4 sweep one pivot each (one
   reciprocal, nine 64-bit products) into ``-N2^-1``; stage 5 scales by the mixer
   format's column constants; stages 6-7 assemble rows 1-3 and 4-6 of
   ``pinv(E Lambda) = Lambda E^T (E Lambda^2 E^T)^-1`` and stage 7 publishes it. A
   published mixer uses the estimates of 13 frames earlier (102 ms).

Formats: estimates Q16 in the state (Q14 as operands and outputs); rotor speed
squared in RU (``u_q4 >> 9``); model, error filters Q12; h(e) reads the error in Q10;
the 4x4 work matrix Q24. Every product is bounded in the comments by its operands'
ranges; all int32 except the ``mulsr64`` of the solve. The solve's entries stay in
int32 for every estimate set whose pivots pass ``PIVOT_MIN_Q24`` and whose inverse is
below 2**7; beyond that (several rotors near the abandonment threshold at once) its
sums wrap exactly as the C twin's ``uint32_t`` arithmetic does (``wrap32``), so the
two stay bit-identical, and the mixer is wrong but flagged only by AFLAG_CLIP.
"""

from __future__ import annotations

from firmware import adaptive_constants as A
from firmware import law_constants as LC
from firmware.cint import clamp, div, mulsr, mulsr64, recip_norm, sat16, wrap32
from firmware.law.adaptive_structs import (
    AdaptiveInputs,
    AdaptiveOutputs,
    AdaptiveState,
    AdaptiveTable,
)

N_ROTORS = 6
MIX_COLS = 4

AFLAG_ADAPTED = 1
"""The estimates were updated this frame (the gate was open)."""
AFLAG_PUBLISHED = 2
"""A new mixer was published this frame (stage 7 of a valid recomputation)."""
AFLAG_SINGULAR = 4
"""The recomputation in progress met a pivot below PIVOT_MIN_Q24: the mixer is kept."""
AFLAG_CLIP = 8
"""An entry of the mixer being assembled was saturated to int16."""
AFLAG_CLAMP = 16
"""An estimate hit LAMBDA_MIN / LAMBDA_MAX this frame."""

LAM = tuple(f"lam_q16_{i + 1}" for i in range(N_ROTORS))
U = tuple(f"u_q4_{i + 1}" for i in range(N_ROTORS))
SNAP = tuple(f"snap_q14_{i + 1}" for i in range(N_ROTORS))
ULAG = tuple(f"ulag_{i + 1}" for i in range(N_ROTORS))
ERR = ("err_w_q12", "err_p_q12", "err_q_q12", "err_r_q12")
MEAS = ("wdot_q8", "pdot_q8", "qdot_q8", "rdot_q8")
MIX = tuple(f"mix_{i + 1}_{j}" for i in range(N_ROTORS) for j in range(MIX_COLS))
NEXT = tuple(f"next_{i + 1}_{j}" for i in range(N_ROTORS) for j in range(MIX_COLS))
G = tuple(f"g_{a}_{j}" for a in range(4) for j in range(MIX_COLS))
OUT_LAM = tuple(f"lam_q14_{i + 1}" for i in range(N_ROTORS))

PRED = ((A.PRED_W, A.PRED_W_SHIFT), (A.PRED_P, A.PRED_P_SHIFT), (A.PRED_Q, A.PRED_Q_SHIFT),
        (A.PRED_R, A.PRED_R_SHIFT))  # fmt: skip
XK = ((A.X_W, A.X_W_SHIFT), (A.X_P, A.X_P_SHIFT), (A.X_Q, A.X_Q_SHIFT), (A.X_R, A.X_R_SHIFT))
MIXC = ((A.MIXC_0, A.MIXC_0_SHIFT), (A.MIXC_1, A.MIXC_1_SHIFT), (A.MIXC_2, A.MIXC_2_SHIFT),
        (A.MIXC_3, A.MIXC_3_SHIFT))  # fmt: skip


def _n_name(a: int, b: int) -> str:
    """Field of the symmetric work matrix entry (a, b)."""
    return f"n_{a}{b}" if a <= b else f"n_{b}{a}"


def adaptive_reset() -> AdaptiveState:
    """Power-up (and disarmed) state: every estimate 1, filters 0, nominal mixer published."""
    st = AdaptiveState()
    for name in LAM:
        setattr(st, name, A.LAMBDA_ONE_Q16)
    for n in range(N_ROTORS * MIX_COLS):
        setattr(st, MIX[n], LC.MIXERS[n])
        setattr(st, NEXT[n], LC.MIXERS[n])
    return st


def project_q10(eh: list[int]) -> tuple[int, int, int]:
    """h(e) of 3.40 with the thesis's rule: ``(k, e_uk, e_un)`` (k = 0..5, contributions
    in RU) from the error ``eh`` = (wdot, pdot, qdot, rdot), Q10 (int16 each).

    ``x_a = e_a / D_a`` (RU, clamped to ``X_MAX``); candidates 0..2 are computed, 3..5 are their exact negatives (opposite rotors);
    the scores are ``36 var(d)`` on ``|d_a - d_b| >> 2`` (below 2**30 with
    ``|d| <= 2 X_MAX``): n = 2: ``9 (d0 - d1)^2``; n = 3: ``4 sum of the pairs' squares``.
    """
    x = [0] * 4
    for a in range(4):
        x[a] = clamp(mulsr(eh[a], XK[a][0], XK[a][1]), -A.X_MAX, A.X_MAX)  # < 2**29
    s_val = A.HE_W_SIGN * x[0]
    var = [0] * N_ROTORS
    uk = [0] * N_ROTORS
    un = [0] * N_ROTORS
    for k in range(3):
        d = [0, 0, 0]
        n = 0
        for a in range(3):
            c = A.HE_COEF[3 * a + k]
            if c != 0:
                d[n] = c * x[a + 1]  # |d| <= 2 X_MAX
                n += 1
        if n == 2:
            t = abs(d[0] - d[1]) >> 3
            v = 9 * (t * t)
            m = mulsr(d[0] + d[1], 1, 1)
        else:
            t0 = abs(d[0] - d[1]) >> 3
            t1 = abs(d[0] - d[2]) >> 3
            t2 = abs(d[1] - d[2]) >> 3
            v = 4 * (t0 * t0 + t1 * t1 + t2 * t2)
            m = mulsr(d[0] + d[1] + d[2], A.INV3, A.INV3_SHIFT)  # 96000 INV3 < 2**30
        var[k] = v
        var[k + 3] = v
        un[k] = mulsr(s_val - m, A.INV6, A.INV6_SHIFT)  # |s - m| <= 48000
        uk[k] = sat16(un[k] + m)
        un[k + 3] = mulsr(s_val + m, A.INV6, A.INV6_SHIFT)
        uk[k + 3] = sat16(un[k + 3] - m)
    best = 0
    for k in range(1, N_ROTORS):
        if var[k] < var[best] or (var[k] == var[best] and abs(un[k]) < abs(un[best])):
            best = k
    return best, uk[best], un[best]


def adaptive_table(
    gamma_q8: int, eps_ru: int, lambda_min_q14: int, lambda_max_q14: int, abandon_q14: int
) -> AdaptiveTable:
    """The RAM parameter table of the settings' adaptive fields (C twin ``adaptive_set_table``).

    Inputs in the settings' units, within ``protocol.messages.SETTINGS_LIMITS`` (the
    caller validated them, ``firmware.eeprom.validate``): ``gamma_q8`` gamma of 3.41 in
    1/s, Q8 (1..4096); ``eps_ru`` eps of 3.10 in RU = 32 (rad/s)^2 (1..32767);
    ``lambda_min_q14`` / ``lambda_max_q14`` the clamps of lambda_hat, Q14 (0..16384,
    16384..32767); ``abandon_q14`` the abandonment threshold, Q14 (0..16384).

    * gamma: 3.41 runs every ``ADAPT_PERIOD`` frames and multiplies a Q14 product into
      the Q16 estimate, so the multiplier is ``4 T gamma = gamma_q8 / 2**GAMMA_Q8_TG_SHIFT``
      (``T`` = 4/128 s: 2**11). ``tg = gamma_q8 << n``, ``tg_shift = 11 + n`` with the
      largest ``n`` that keeps ``tg <= TABLE_MANT_MAX`` (16383): exact, no rounding (the
      generator's ``qk_bounded`` normal form, so gamma = 2/s, 512, gives 8192, 15).
      ``tg < 2**14`` keeps the 3.41 product ``|lam14 ratio / 2**14| tg`` below 2**30.
    * eps: ``eps_ru`` as is; its reciprocal ``2**14 / eps_ru`` as ``inv_eps_q14 /
      2**inv_eps_shift``, ``inv_eps_shift`` the largest ``s`` with
      ``round(2**(15 + s) / eps_ru) <= 16383`` (0 if none: eps_ru 1 and 2),
      ``inv_eps_q14 = round(2**(14 + s) / eps_ru)``, rounded half up with one integer
      division each (``(2**k + eps_ru // 2) // eps_ru``; no exact half occurs, so this is
      the generator's ``round``: 659 gives 12729, 9). At most 16384 (eps_ru 1), so
      ``|e_u inv_eps_q14| < 2**29``. The divisions run here only, never in the frame.
    * clamps: Q14 -> Q16, ``<< 2`` (exact).
    * abandonment: Q14 as is.
    * the rounding terms of the two shifts (``2**(shift - 1)``, 0 for shift 0), for the
      C twin (``adaptive_step`` here uses ``mulsr``, which forms the same term).
    """
    tg = gamma_q8
    tg_shift = A.GAMMA_Q8_TG_SHIFT
    while tg > 0 and tg << 1 <= A.TABLE_MANT_MAX:
        tg <<= 1
        tg_shift += 1
    half = eps_ru >> 1
    s = 0
    while div((1 << (15 + s)) + half, eps_ru) <= A.TABLE_MANT_MAX:
        s += 1
    inv = div((1 << (14 + s)) + half, eps_ru)
    return AdaptiveTable(
        tg,
        tg_shift,
        eps_ru,
        inv,
        s,
        lambda_min_q14 << 2,
        lambda_max_q14 << 2,
        abandon_q14,
        1 << (tg_shift - 1),
        (1 << (s - 1)) if s > 0 else 0,
    )


def factory_table() -> AdaptiveTable:
    """The table of the factory settings: the generated constants of ``AdaptiveParams``
    (what the unit read before the settings were live)."""
    return AdaptiveTable(
        A.TG,
        A.TG_SHIFT,
        A.EPS_RU,
        A.INV_EPS_Q14,
        A.INV_EPS_Q14_SHIFT,
        A.LAMBDA_MIN_Q16,
        A.LAMBDA_MAX_Q16,
        A.ABANDON_Q14,
        1 << (A.TG_SHIFT - 1),
        (1 << (A.INV_EPS_Q14_SHIFT - 1)) if A.INV_EPS_Q14_SHIFT > 0 else 0,
    )


def _ratio_q14(eu: int, r: int, tab: AdaptiveTable) -> int:
    """``e_u g(r, eps)`` of 3.10 in Q14 (``e_u``, ``r`` in RU, ``|r| <= ADA_R_MAX``; eps
    and its reciprocal from ``tab``).

    A negative ``r`` (a reversing rotor, NOT THE HARDWARE) outside the dead zone is
    ``-(e_u g(-r))``, saturated: g is odd, ``g(-r) = -g(r)``; inside it ``r / eps^2``
    takes the sign itself.
    """
    eps = tab.eps_ru
    if r < -eps:
        return sat16(-_ratio_q14(eu, -r, tab))
    if r > eps:
        # 2 <= r < 2**15: e = 30 - m, m = 1..14, e - 14 in 2..15; |eu rec| < 2**30
        rec, e = recip_norm(r)
        return sat16((eu * rec + (1 << (e - 15))) >> (e - 14))
    a = sat16(mulsr(eu, tab.inv_eps_q14, tab.inv_eps_shift))  # e_u / eps, Q14
    b = mulsr(r, tab.inv_eps_q14, tab.inv_eps_shift)  # r / eps <= 1, Q14 (<= 2**14)
    return sat16(mulsr(a, b, 14))


def adaptive_step(
    inp: AdaptiveInputs, st: AdaptiveState, tab: AdaptiveTable
) -> tuple[AdaptiveOutputs, AdaptiveState]:
    """One 128 Hz frame of the adaptive law; returns the outputs and the new state.

    ``tab``: the RAM parameter table (:func:`adaptive_table`), read, never changed."""
    out = AdaptiveOutputs()
    if not inp.armed:
        s = adaptive_reset()
        for i in range(N_ROTORS):
            setattr(out, OUT_LAM[i], A.LAMBDA_ONE_Q16 >> 2)
        for n in range(N_ROTORS * MIX_COLS):
            setattr(out, MIX[n], getattr(s, MIX[n]))
        return out, s
    s = st.copy()
    flags = 0

    # ------------------------------------------------ 2. r = lambda_hat ulag (RU)
    # the rotors deliver the command through the motor lag: the model uses the lag
    # state before this frame's command (the one the measured rates respond to)
    r = [0] * N_ROTORS
    lam14 = [0] * N_ROTORS
    # (signed: a reversing rotor, NOT THE HARDWARE, is commanded omega |omega| < 0;
    # every other command is >= 0 and takes the same path as before)
    dsum = 0  # this frame's lag change weighted by E's rdot row: the next frame's reaction
    for i in range(N_ROTORS):
        lam14[i] = getattr(s, LAM[i]) >> 2
        ul = getattr(s, ULAG[i])  # RU, -ADA_R_MAX .. ADA_R_MAX
        if lam14[i] <= 0:
            r[i] = 0  # an estimate at (or, in a corrupt state, below) 0 delivers nothing
        else:
            r[i] = clamp(mulsr(ul, lam14[i], 14), -A.ADA_R_MAX, A.ADA_R_MAX)  # |ul lam14| < 2**30
        u = clamp(getattr(inp, U[i]) >> A.ADA_U_SHIFT, -A.ADA_R_MAX, A.ADA_R_MAX)
        # between ul and u (LAG < 2**15), so within +-ADA_R_MAX; |u - ul| LAG < 2**30
        step = mulsr(u - ul, A.LAG, A.LAG_SHIFT)  # |step| <= 9,480
        dsum += A.E2[18 + i] * step  # |dsum| <= 6 x 2 x 9,480 < 2**17
        setattr(s, ULAG[i], ul + step)

    # ------------------------------------------------ 3. model, error, filter
    eh = [0] * 4
    for a in range(4):
        sum2 = 0
        for i in range(N_ROTORS):
            sum2 += A.E2[6 * a + i] * r[i]  # |sum2| <= 12 ADA_R_MAX < 2**19
        pred = mulsr(sum2, PRED[a][0], PRED[a][1])  # K <= 2047: < 2**30
        if a == 3:
            # the rotors' spin-up reaction (docs/control.md): the last frame's change of
            # the lagged commands; |react| < 2**17, REACT < 2**14
            pred += mulsr(s.react, A.REACT, A.REACT_SHIFT)
        meas = getattr(inp, MEAS[a]) << 4  # Q8 -> Q12
        err = getattr(s, ERR[a])
        err = err + mulsr(sat16((meas - pred - err) >> 2), A.MEAS, A.MEAS_SHIFT)
        setattr(s, ERR[a], err)
        eh[a] = sat16(err >> 2)  # Q10
    s.react = dsum

    # ------------------------------------------------ 4., 5. the slot of this frame
    # frame mod 4: 0 h(e), 1 3.41, 2 and 3 one mixer stage each (the cycle budget)
    slot = s.frame & 3
    if slot == 0:
        k, e_uk, e_un = project_q10(eh)
        s.he_k = k
        s.he_uk = e_uk
        s.he_un = e_un
    else:
        k, e_uk, e_un = s.he_k, s.he_uk, s.he_un
    if slot == 1 and inp.in_air and inp.enabled and not inp.saturated:
        flags |= AFLAG_ADAPTED
        for i in range(N_ROTORS):
            eu = e_uk if i == k else e_un
            ratio = _ratio_q14(eu, r[i], tab)
            # |lam14 ratio| >> 14 <= 65534 (lam14 <= 32767), times tg < 2**14: < 2**30
            step = mulsr(mulsr(lam14[i], ratio, 14), tab.tg, tab.tg_shift)
            lam = getattr(s, LAM[i]) + step
            if lam <= tab.lambda_min_q16:
                lam = tab.lambda_min_q16
                flags |= AFLAG_CLAMP
            elif lam >= tab.lambda_max_q16:
                lam = tab.lambda_max_q16
                flags |= AFLAG_CLAMP
            setattr(s, LAM[i], lam)

    # ------------------------------------------------ 6. one stage of 3.42
    stage = ((s.frame >> 2) << 1) | (slot - 2) if slot >= 2 else -1
    if stage == 0:
        mu = [0] * N_ROTORS
        for i in range(N_ROTORS):
            l14 = getattr(s, LAM[i]) >> 2
            if l14 < tab.abandon_q14:
                l14 = 0
            setattr(s, SNAP[i], l14)
            mu[i] = (l14 * l14) >> 4  # Q24, < 2**26 (l14 <= 32767: lambda_max below 2)
        for a in range(4):
            for b in range(a, 4):
                acc = 0
                for i in range(N_ROTORS):
                    acc += (A.E2[6 * a + i] * A.E2[6 * b + i]) * mu[i]  # < 24 * 2**26 < 2**31
                setattr(s, _n_name(a, b), acc)
        s.solve_ok = 1
        s.clip = 0
    elif 1 <= stage <= 4:
        if s.solve_ok:
            kp = stage - 1
            piv = getattr(s, _n_name(kp, kp))
            if piv < A.PIVOT_MIN_Q24:
                s.solve_ok = 0
            else:
                rec, e = recip_norm(piv)  # piv >= 2**18: e in 33..45
                t = [0] * 4
                for i in range(4):
                    if i != kp:
                        t[i] = mulsr64(getattr(s, _n_name(i, kp)), rec, e - 24)  # a_ik / a_kk
                for i in range(4):
                    if i == kp:
                        continue
                    for j in range(i, 4):
                        if j == kp:
                            continue
                        name = _n_name(i, j)
                        prod = mulsr64(getattr(s, _n_name(i, kp)), t[j], 24)
                        setattr(s, name, wrap32(getattr(s, name) - prod))
                for i in range(4):
                    if i != kp:
                        setattr(s, _n_name(i, kp), t[i])
                setattr(s, _n_name(kp, kp), -(rec << (48 - e)))  # -1/a_kk, Q24
    elif stage == 5:
        if s.solve_ok:
            for a in range(4):
                for j in range(MIX_COLS):
                    xa = wrap32(-getattr(s, _n_name(a, j)))  # N2^-1, Q24
                    setattr(s, G[4 * a + j], mulsr64(xa, MIXC[j][0], MIXC[j][1]))
    elif stage >= 6 and s.solve_ok:
        first = 0 if stage == 6 else 3
        for i in range(first, first + 3):
            lam_s = getattr(s, SNAP[i])
            for j in range(MIX_COLS):
                y = 0
                for a in range(4):
                    y = wrap32(y + A.E2[6 * a + i] * getattr(s, G[4 * a + j]))
                v = mulsr64(y, lam_s, 18)
                if v > 32767 or v < -32768:
                    s.clip = 1
                setattr(s, NEXT[4 * i + j], sat16(v))
        if stage == 7:
            mask = 0
            for i in range(N_ROTORS):
                if getattr(s, SNAP[i]) == 0:
                    mask |= 1 << i
            for n in range(N_ROTORS * MIX_COLS):
                setattr(s, MIX[n], getattr(s, NEXT[n]))
            s.abandoned = mask
            flags |= AFLAG_PUBLISHED
    frame = s.frame + 1
    if frame >= A.MIXER_PERIOD:
        frame = 0
    s.frame = frame
    if not s.solve_ok:
        flags |= AFLAG_SINGULAR
    if s.clip:
        flags |= AFLAG_CLIP

    for i in range(N_ROTORS):
        setattr(out, OUT_LAM[i], getattr(s, LAM[i]) >> 2)
    out.rotor = k + 1
    out.e_uk = e_uk
    out.e_un = e_un
    for n in range(N_ROTORS * MIX_COLS):
        setattr(out, MIX[n], getattr(s, MIX[n]))
    out.abandoned = s.abandoned
    out.flags = flags
    return out, s


__all__ = [
    "AFLAG_ADAPTED",
    "AFLAG_CLAMP",
    "AFLAG_CLIP",
    "AFLAG_PUBLISHED",
    "AFLAG_SINGULAR",
    "AdaptiveInputs",
    "AdaptiveOutputs",
    "AdaptiveState",
    "AdaptiveTable",
    "adaptive_reset",
    "adaptive_step",
    "adaptive_table",
    "factory_table",
    "project_q10",
]
