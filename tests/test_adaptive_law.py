"""The integer adaptive law (firmware/law/adaptive.py) against its float reference
(firmware/design/adaptive.py): the same rotor from h(e), the mixer 3.42 within its
quantisation bound, abandonment, the 95 % time of a step, gating and reset, and its
generated constants up to date."""

from __future__ import annotations

import math

import numpy as np
import pytest

from firmware import adaptive_constants as A
from firmware import law_constants as LC
from firmware.design import adaptive as ad
from firmware.design import adaptive_constants as gen
from firmware.law.adaptive import (
    AFLAG_ADAPTED,
    AFLAG_CLIP,
    AFLAG_PUBLISHED,
    LAM,
    MIX,
    AdaptiveInputs,
    AdaptiveState,
    adaptive_reset,
    adaptive_step,
    factory_table,
    project_q10,
)
from plant.params import HEXA_XL, hover_rotor_speed_rad_s, static_rotor_coefficients

E = ad.hexa_e()
W2_HOVER = hover_rotor_speed_rad_s(HEXA_XL) ** 2
TAU_REACT_S = HEXA_XL.rotor_inertia_kg_m2 / (
    2 * hover_rotor_speed_rad_s(HEXA_XL) * static_rotor_coefficients(HEXA_XL)[1]
)
"""The rotors' spin-up reaction in rdot, linearised at hover: rdot += tau_r d/dt (E_r w)."""
RU = 32.0
MIX_SCALE = np.array([2.0 ** (getattr(LC, f"MIX_SHIFT_{j}") - 4) for j in range(4)])
"""Real mixer entry (rad/s)^2 per command unit -> LawState.mix_* LSB, per column."""


def test_generated_constants_are_up_to_date():
    consts = gen.constants()
    assert gen.DEFAULT_PY.read_text() == gen.python_source(consts), (
        "stale: run python3 -m firmware.design.adaptive_constants"
    )
    assert gen.DEFAULT_H.read_text() == gen.c_header(consts), (
        "stale: run python3 -m firmware.design.adaptive_constants"
    )


def test_integer_structure_of_e_matches_the_plant():
    d, e2 = gen.structure(E)
    assert np.allclose(d[:, None] * e2 / 2.0, E, rtol=1e-12, atol=0)
    assert tuple(e2.ravel()) == A.E2


# --------------------------------------------------------------------------- h(e)
def _hover_commands(rng: np.random.Generator) -> np.ndarray:
    """The reference test's vectors: hover omega^2 plus a random attitude command."""
    cmd = np.array([0.0, *rng.uniform(-8.0, 8.0, 3)])
    return W2_HOVER + np.linalg.pinv(E) @ cmd


def _q10(e: np.ndarray) -> list[int]:
    return [int(round(v * 1024)) for v in e]


@pytest.mark.parametrize("lam_k", [0.0, 0.5, 0.8, 1.2])
@pytest.mark.parametrize("k", range(6))
def test_integer_projection_picks_the_same_rotor_as_the_float_one(k, lam_k):
    rng = np.random.default_rng(100 * k + int(10 * lam_k))  # the reference test's seeds
    for _ in range(5):
        r = _hover_commands(rng)
        lam = np.ones(6)
        lam[k] = lam_k
        e = ad.ideal_error(E, lam, np.ones(6), r)
        ref = ad.project(e, E)
        kk, e_uk, e_un = project_q10(_q10(e))
        assert kk == ref.rotor == k
        # contributions within the quantisation: x_a from a Q10 error (half an LSB
        # through 1/D_a, <= 4.9 RU for the r row) and the closed form's roundings;
        # beyond X_MAX (2.4 hover omega^2: these vectors' 8 rad/s^2 of yaw reach 2.9)
        # the quotients saturate, the contribution keeps its sign and is at least
        # the clamp
        if abs(ref.e_u[k]) < (A.X_MAX - 50) * RU:
            assert abs(e_uk * RU - ref.e_u[k]) <= 12 * RU + 1e-4 * abs(ref.e_u[k])
            assert abs(e_un * RU - ref.e_un[k]) <= 6 * RU
        else:
            assert np.sign(e_uk) == np.sign(ref.e_u[k]) and abs(e_uk) >= A.X_MAX - 50


def test_integer_projection_of_no_error_is_rotor_1_with_zero_contributions():
    assert project_q10([0, 0, 0, 0]) == (0, 0, 0)  # float: all tie, first wins


def test_opposite_candidates_tie_exactly_and_the_nominal_error_decides():
    # a pure pitch error from rotor 1 or 4 with the same thrust loss: only |e_un| tells
    for k in (0, 3):
        lam = np.ones(6)
        lam[k] = 0.7
        e = ad.ideal_error(E, lam, np.ones(6), np.full(6, W2_HOVER))
        assert project_q10(_q10(e))[0] == ad.project(e, E).rotor == k


# --------------------------------------------------------------------------- mixer 3.42
def _mixer_of(lam: np.ndarray, *, want_flags: bool = False):
    """Run the integer unit one recomputation (MIXER_PERIOD frames) from stage 0 on the ground (no adaptation) with
    these estimates; the published mixer in LawState units, the state, the abandoned
    mask (and the OR of the frames' flags)."""
    st = adaptive_reset()
    for i in range(6):
        setattr(st, LAM[i], int(round(lam[i] * 65536)))
    inp = AdaptiveInputs(armed=1, in_air=0, enabled=1)
    flags = 0
    for _ in range(A.MIXER_PERIOD):
        out, st = adaptive_step(inp, st, factory_table())
        flags |= out.flags
    assert flags & AFLAG_PUBLISHED
    mix = np.array([getattr(out, n) for n in MIX], dtype=float).reshape(6, 4)
    if want_flags:
        return mix, st, out.abandoned, flags
    return mix, st, out.abandoned


def _float_mixer(st: AdaptiveState) -> np.ndarray:
    """The float 3.42 of the estimates the integer unit snapshotted (Q14), in mixer LSB."""
    snap = np.array([getattr(st, f"snap_q14_{i + 1}") for i in range(6)]) / 16384.0
    return ad.reconfigured_mixer(E, snap, abandon_below=1e-12) * MIX_SCALE


def _bound(st: AdaptiveState, ref: np.ndarray) -> np.ndarray:
    """Derived quantisation bound of each mixer entry, LSB (docs/control.md):
    1.5 LSB of roundings (the final one, G and the row sums), plus the solve's relative
    error: four pivots, each reciprocal within 2**-14 and products rounded at 2**-24,
    amplified by the condition number of N2 (first order), on the row's scale."""
    snap = np.array([getattr(st, f"snap_q14_{i + 1}") for i in range(6)]) / 16384.0
    d, e2 = gen.structure(E)
    n2 = e2 @ np.diag(snap**2) @ e2.T
    kappa = np.linalg.cond(n2)
    rel = 4 * kappa * (2.0**-14 + 16 * 2.0**-24 * np.max(np.abs(np.linalg.inv(n2))))
    col = np.max(np.abs(ref), axis=0)
    return np.broadcast_to(1.5 + rel * col[None, :], ref.shape)


def test_integer_mixer_at_unit_estimates_equals_the_nominal_mixer_within_one_lsb():
    mix, _, abandoned = _mixer_of(np.ones(6))
    assert abandoned == 0
    assert np.max(np.abs(mix - np.array(LC.MIXERS[:24]).reshape(6, 4))) <= 1


@pytest.mark.parametrize("seed", range(40))
def test_integer_mixer_equals_float_pinv_within_the_derived_bound(seed):
    rng = np.random.default_rng(seed)
    lam = rng.uniform(0.3, 1.5, 6)
    if seed % 4 == 0:
        lam[seed % 6] = rng.uniform(0.1, 0.3)  # one weak rotor
    if seed % 4 == 1:
        lam[seed % 6] = 0.0  # one abandoned
    mix, st, _, flags = _mixer_of(lam, want_flags=True)
    ref = _float_mixer(st)
    inside = np.abs(ref) < 32767
    err = np.abs(mix - np.clip(ref, -32768, 32767))
    assert np.all(err[inside] <= _bound(st, ref)[inside]), (err.max(), _bound(st, ref).min())
    # entries beyond int16 (a weak rotor's yaw column) are saturated and flagged
    assert bool(flags & AFLAG_CLIP) == (not np.all(inside))
    assert np.all(err[~inside] <= 1)


def test_lost_rotor_1_gets_row_zero_and_collective_shares_of_the_thesis():
    mix, _, abandoned = _mixer_of(np.array([0.0, 1, 1, 1, 1, 1]))
    assert abandoned == 0b000001
    assert np.all(mix[0] == 0)
    nominal = np.array(LC.MIXERS[:24], dtype=float).reshape(6, 4)
    shares = mix[:, 0] / nominal[:, 0]
    # within quantisation: 2 LSB of ~10,750 per entry
    assert shares == pytest.approx([0.0, 1.5, 1.5, 0.0, 1.5, 1.5], abs=2.0 / 10748 * 1.5 + 1e-4)


@pytest.mark.parametrize("k", range(6))
def test_a_rotor_below_the_abandonment_threshold_gets_an_exact_zero_row(k):
    lam = np.ones(6)
    lam[k] = 0.09
    mix, _, abandoned = _mixer_of(lam)
    assert abandoned == 1 << k
    assert np.all(mix[k] == 0)
    lam[k] = 0.11
    mix, _, abandoned = _mixer_of(lam)
    assert abandoned == 0 and np.any(mix[k] != 0)


# --------------------------------------------------------------------------- 3.41 in time
def _fly(lam_true, frames: int, u_w2: np.ndarray, *, in_air: int = 1, enabled: int = 1,
         saturated: int = 0, st: AdaptiveState | None = None,
         react: bool | None = None):  # fmt: skip
    """Close the integer unit over frames against a noise-free plant: the rotors deliver
    u through the motor lag, scaled by the true effectiveness, and their spin-up reaction
    (``react``: the last frame's speed change, whatever the effectiveness) acts on rdot;
    by default exactly when the unit's model has it (``REACT``), so that the plant is the
    unit's model."""
    st = st or adaptive_reset()
    if react is None:
        react = A.REACT != 0
    a = 1.0 - math.exp(-1.0 / 128 / HEXA_XL.motor_time_constant_s)
    lagged = np.zeros(6)
    previous = np.zeros(6)
    outs = []
    u_of = u_w2 if callable(u_w2) else (lambda f: u_w2)
    for f in range(frames):
        u_w2 = u_of(f)
        meas = E @ (lam_true(f) * lagged)
        if react:
            meas[3] += TAU_REACT_S * 128 * (E[3] @ (lagged - previous))
        previous = lagged
        inp = AdaptiveInputs(
            *[int(round(v * 256)) for v in meas],
            *[int(round(v * 16)) for v in u_w2],
            armed=1, in_air=in_air, enabled=enabled, saturated=saturated,
        )  # fmt: skip
        out, st = adaptive_step(inp, st, factory_table())
        lagged = lagged + a * (u_w2 - lagged)
        outs.append(out)
    return outs, st


@pytest.mark.parametrize("k", range(6))
def test_step_to_half_effectiveness_reaches_95_percent_in_1_5_s(k):
    """FTC-3 with the integer unit: 95 % of the step by 3/gamma = 1.5 s +-10 %."""
    t0 = 256  # 2 s of settling first (lag and filter states)
    u = np.full(6, W2_HOVER) + np.linalg.pinv(E) @ np.array([0.0, 2.0, -1.0, 0.5])

    def lam_true(f: int) -> np.ndarray:
        lam = np.ones(6)
        if f >= t0:
            lam[k] = 0.5
        return lam

    outs, _ = _fly(lam_true, t0 + 3 * 128, u)
    lk = np.array([getattr(o, f"lam_q14_{k + 1}") for o in outs]) / 16384.0
    assert np.all(np.abs(lk[:t0] - 1.0) < 0.002)  # the start-up transient of the filters
    t95 = (int(np.argmax(lk[t0:] <= 1.0 - 0.95 * 0.5)) + 1) / 128
    assert t95 == pytest.approx(1.5, rel=0.10)
    assert lk[-1] == pytest.approx(0.5, abs=0.01)
    others = [getattr(outs[-1], f"lam_q14_{i + 1}") / 16384.0 for i in range(6) if i != k]
    assert np.allclose(others, 1.0, atol=0.01)
    # while the error lasts; t0 is a multiple of ADAPT_PERIOD, so h(e) runs on the
    # fault's frame (otherwise its choice would show up to 3 frames later)
    assert t0 % A.ADAPT_PERIOD == 0
    assert all(o.rotor == k + 1 for o in outs[t0 + 2 : t0 + 128])


def test_the_yaw_model_can_carry_the_rotors_spin_up_reaction(monkeypatch):
    """A yaw-command step with every rotor effective, against a plant whose rotors' spin-up
    reaction acts on rdot: with the reaction in the unit's rdot model (REACT of
    ``AdaptiveParams(spin_up_reaction=True)``) no estimate leaves 1 by more than 0.01;
    the thesis's E alone (REACT 0, the default, docs/control.md) reads it as a large yaw
    error and moves the estimates."""
    on = {c.name: c.value for c in gen.constants(ad.AdaptiveParams(spin_up_reaction=True))}
    off = {c.name: c.value for c in gen.constants(ad.AdaptiveParams(spin_up_reaction=False))}
    assert on["REACT"] > 0 and off["REACT"] == 0
    assert {True: on, False: off}[ad.DEFAULT.spin_up_reaction]["REACT"] == A.REACT
    monkeypatch.setattr(A, "REACT", on["REACT"])
    monkeypatch.setattr(A, "REACT_SHIFT", on["REACT_SHIFT"])
    u0 = np.full(6, W2_HOVER)
    u1 = u0 + np.linalg.pinv(E) @ np.array([0.0, 0.0, 0.0, 0.5])  # 0.5 rad/s^2 of yaw

    def u(f: int) -> np.ndarray:
        return u1 if 256 <= f < 384 else u0

    def ones(f: int) -> np.ndarray:
        return np.ones(6)

    with_r, _ = _fly(ones, 512, u, react=True)
    monkeypatch.setattr(A, "REACT", 0)  # the thesis's E, against the same plant
    without, _ = _fly(ones, 512, u, react=True)

    def dev(outs) -> float:
        return max(
            abs(getattr(o, f"lam_q14_{i + 1}") / 16384 - 1) for o in outs[250:] for i in range(6)
        )

    def err(outs) -> int:
        return max(abs(o.e_uk) for o in outs[250:])

    assert dev(with_r) < 0.01
    assert dev(without) > 5 * dev(with_r)
    assert err(without) > 20 * err(with_r)


@pytest.mark.parametrize("gate", ["in_air", "enabled", "saturated"])
def test_no_adaptation_unless_in_the_air_enabled_and_not_saturated(gate):
    kw = {"in_air": 1, "enabled": 1, "saturated": 0}
    kw[gate] = 1 - kw[gate]
    outs, _ = _fly(lambda f: np.array([0.5, 1, 1, 1, 1, 1]), 200, np.full(6, W2_HOVER), **kw)
    assert all(o.lam_q14_1 == 16384 and not o.flags & AFLAG_ADAPTED for o in outs)


def test_estimates_move_only_in_the_3_41_slot_of_the_schedule():
    """3.41 runs in slot 1 of every ADAPT_PERIOD frames (docs/control.md, the schedule)."""
    outs, _ = _fly(lambda f: np.array([0.5, 1, 1, 1, 1, 1]), 64, np.full(6, W2_HOVER))
    adapted = [f for f, o in enumerate(outs) if o.flags & AFLAG_ADAPTED]
    assert adapted == [f for f in range(64) if f % A.ADAPT_PERIOD == 1]
    lam = [o.lam_q14_1 for o in outs]
    assert all(lam[f] == lam[f - 1] for f in range(1, 64) if f % A.ADAPT_PERIOD != 1)
    assert lam[-1] < 16384  # and they do move


def test_the_motor_lag_settles_within_3_ru_of_a_constant_command():
    """The int16 lag state's rounding dead band: alpha |u - ul| < 1/2 (docs/control.md)."""
    alpha = A.LAG / 2**A.LAG_SHIFT
    for w2 in (0.3 * W2_HOVER, W2_HOVER, 2.0 * W2_HOVER):
        _, st = _fly(lambda f: np.ones(6), 300, np.full(6, w2))
        u_ru = int(round(w2 * 16)) >> A.ADA_U_SHIFT
        for i in range(6):
            err = abs(getattr(st, f"ulag_{i + 1}") - u_ru)
            assert err < 0.5 / alpha and err <= 3


def test_disarm_resets_every_estimate_and_the_nominal_mixer():
    _, st = _fly(lambda f: np.array([0.0, 1, 1, 1, 1, 1]), 1500, np.full(6, W2_HOVER))
    assert st.lam_q16_1 < 0.1 * 65536 and st.abandoned == 1
    out, st2 = adaptive_step(AdaptiveInputs(armed=0), st, factory_table())
    assert st2 == adaptive_reset()
    assert [getattr(out, n) for n in MIX] == list(LC.MIXERS[:24])
    assert out.lam_q14_1 == 16384 and out.abandoned == 0


def test_estimates_stay_within_their_clamps():
    outs, _ = _fly(lambda f: np.array([1.5, 1, 1, 1, 1, 1]) * 1.4, 1500, np.full(6, W2_HOVER))
    assert all(0 <= o.lam_q14_1 <= A.LAMBDA_MAX_Q16 >> 2 for o in outs)
