"""Float reference of the chapter-3 failure-tolerant adaptive law (thesis 3.9-3.42).

Information
-----------
This is the law as the thesis writes it, in SI floats, for design and for judging a
future integer port (``firmware/law/``). Nothing here runs on the FlightCtrl.

General, critically actuated case (section 3.2): the plant is
``xdot_c = f(x) + B Lambda u`` with ``B`` square and invertible and ``Lambda`` the
positive diagonal of actuator effectiveness. The control is ``u = Lambda_hat^-1 r``
(3.4); the measured error ``e~ = xdot~_c - xdot_mc`` (3.6) drives

    d/dt Lambda_hat = gamma diag(B^-1 e~) Lambda_hat diag(g(r, eps))        (3.9)

with the protected inverse ``g_i = 1/r_i`` if ``|r_i| > eps`` else ``r_i / eps^2``
(3.10). In the ideal case this is ``d/dt lambda_hat_i = gamma (lambda_i -
lambda_hat_i) kappa_ii`` (3.15), ``kappa_ii = r_i g_i`` (3.13): a first-order lag with
time constant ``1/gamma`` when ``|r_i| > eps`` (3.17-3.18).

Hexacopter (section 3.4): ``B = E`` (2.22) is 4x6 and has no left inverse, so
``B^-1 e~`` is replaced by a projection ``h(e~)`` (3.41) that assumes five rotors share
one error contribution ``e_un`` and one rotor ``k`` has its own ``e_uk`` (3.40):
``e = [E_k, sum_{j!=k} E_j] [e_uk; e_un]``, four equations in two unknowns. For each
candidate ``k`` every solvable pair of equations is solved; the candidate whose
solutions have the smallest variance, then the smallest ``|e_un|``, wins (end of
3.4.1; THESIS_GAPS 1.4.3 shows the second rule is exactly the tie-break between
opposite rotors, whose variances are equal). The mixer is then reconfigured:
``u = (E Lambda_hat)^+ cmd`` (3.42, Moore-Penrose).

Units: ``r`` and ``u`` in absolute rotor speed squared [(rad/s)^2] (THESIS_GAPS
1.6.2: with deviations ``r = 0`` in a steady hover and nothing adapts), so ``E`` is
``plant.params.mixing_matrix(formulation="omega_squared")`` and the errors are in
(m/s^2, rad/s^2, rad/s^2, rad/s^2) for (wdot, pdot, qdot, rdot). ``eps`` is in the
units of ``r``; ``gamma`` in 1/s. The parameters the thesis leaves open are chosen once,
in ``AdaptiveParams``; docs/control.md ("The adaptive law") derives them.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations

import numpy as np

from plant.params import HEXA_XL, HexacopterParams, hover_rotor_speed_rad_s, mixing_matrix

ROTORS = 6
ROWS = ("wdot", "pdot", "qdot", "rdot")


@dataclass(frozen=True)
class AdaptiveParams:
    """The adaptive law's parameters: one place for every value (docs/control.md).

    ``gamma_per_s``: adaptive gain (thesis 7.2.1: 2, time constant 0.5 s).
    ``eps_fraction_of_hover``: the dead zone of the protected inverse 3.10 as a fraction
    of the hover ``omega^2`` (not given by the thesis; 0.1 makes it matter only near
    idle and for the rotor opposite a failed one).
    ``lambda_min`` / ``lambda_max``: clamp of every estimate (3.27 shows noise can drive
    an estimate to 0 or to infinity; 1.5 is above the 120 % of fig. 6.9).
    ``abandon_below``: an estimate below this gets column 0 in the mixer 3.42 (3.4.3
    "must be abandoned"; no threshold is given).
    ``reverse_below``: with a reversible rotor configured (NOT THE HARDWARE, build option
    ``reversible_rotor``), that rotor is mixed signed (allowed below idle and in
    reverse, THESIS_GAPS 1.4.6) while the estimate of the rotor opposite it is below
    this: that rotor is then being identified as failed. Not from the thesis; 0.9 is
    the "seen losing effectiveness" bound of the trials' identification
    (``emulator.testbed.flight.summary.IDENTIFY_LAMBDA_MAX``), twice the 0.05 a 60 s
    hover stays within, and is crossed in about 0.1 s after a total loss (docs/control.md).
    ``spin_up_reaction``: True puts the rotors' spin-up reaction into the integer law's
    rdot model, ``tau_r d/dt (E_r ulag)`` with ``tau_r = I_p / (2 omega_hover c_Q)``
    (0.459 s for the Hexa XL; the LQG design's ``gains.yaw_reaction_ratio`` times the
    motor lag), linearised at hover. The thesis's E (2.22) has only the steady drag
    torque, so every change of the rotor speeds reads as a yaw error. Default False (the
    thesis's model as written): flown over five seeds (docs/control.md, "The rotors'
    spin-up reaction in the yaw model"), the hover linearisation lowered the peak tilt
    but lost the identification of the failed rotor, because after a loss the error
    sits at rotors far from hover speed (the lost one near 2 x, its opposite near 0).
    ``tie_rel``: two candidates' variances closer than this fraction of the largest
    variance are a tie for h(e) (float round-off; opposite rotors tie exactly).
    ``meas_filter_tau_s``: time constant of the first-order low-pass the integer law
    (``firmware/law/adaptive.py``) applies to the error between the measured rates and
    the lagged model prediction, i.e. to both alike (THESIS_GAPS 1.6.2); not given by
    the thesis: short against ``1/gamma`` so it delays the 95 % time by ~0.03 s only.
    ``adapt_period_frames``: the integer law runs h(e) and 3.41 once per this many
    128 Hz frames (32 Hz; the AVR's cycle budget, docs/control.md): frame mod 4 is
    0 h(e), 1 3.41, 2 and 3 one mixer stage each.
    ``mixer_period_frames``: the integer law recomputes 3.42 over this many 128 Hz
    frames (8 Hz), eight stages of the 4x4 solve, two per ``adapt_period_frames``.
    """

    gamma_per_s: float = 2.0
    eps_fraction_of_hover: float = 0.1
    lambda_min: float = 0.0
    lambda_max: float = 1.5
    abandon_below: float = 0.1
    reverse_below: float = 0.9
    spin_up_reaction: bool = False
    tie_rel: float = 1e-9
    meas_filter_tau_s: float = 0.025
    adapt_period_frames: int = 4
    mixer_period_frames: int = 16

    def eps(self, params: HexacopterParams = HEXA_XL) -> float:
        """``eps`` of 3.10 in (rad/s)^2."""
        return self.eps_fraction_of_hover * hover_rotor_speed_rad_s(params) ** 2


DEFAULT = AdaptiveParams()


# --- the general law (section 3.2) ------------------------------------------------------
def protected_inverse(alpha: np.ndarray, eps: float) -> np.ndarray:
    """``g(alpha, eps)`` of 3.10, element-wise: ``1/alpha`` outside the dead zone,
    ``alpha/eps^2`` inside (continuous at ``|alpha| = eps``, 0 at 0)."""
    a = np.asarray(alpha, dtype=float)
    out = a / (eps * eps)
    big = np.abs(a) > eps
    out[big] = 1.0 / a[big]
    return out


def kappa(r: np.ndarray, eps: float) -> np.ndarray:
    """Diagonal of ``K = diag(r) diag(g(r, eps))`` (3.13): 1 outside the dead zone,
    ``r^2/eps^2`` inside."""
    r = np.asarray(r, dtype=float)
    return r * protected_inverse(r, eps)


def lambda_hat_rate(
    b_inv_e: np.ndarray, lambda_hat: np.ndarray, r: np.ndarray, gamma: float, eps: float
) -> np.ndarray:
    """Right-hand side of 3.9 (and, with ``h(e)`` for ``B^-1 e``, of 3.41): the
    diagonal of ``d/dt Lambda_hat`` [1/s], given ``B^-1 e~`` in the units of ``r``."""
    return gamma * np.asarray(b_inv_e) * np.asarray(lambda_hat) * protected_inverse(r, eps)


def ideal_error(
    b: np.ndarray, lam: np.ndarray, lambda_hat: np.ndarray, r: np.ndarray
) -> np.ndarray:
    """The error of a perfect model and measurement (3.8): ``B (Lambda Lambda_hat^-1 - I) r``
    (``u = Lambda_hat^-1 r`` applied to the real plant, minus the model ``B r``)."""
    return b @ ((np.asarray(lam) / np.asarray(lambda_hat) - 1.0) * np.asarray(r))


def error_dynamics_matrix(
    b: np.ndarray, lam: np.ndarray, lambda_hat: np.ndarray, r: np.ndarray, gamma: float, eps: float
) -> np.ndarray:
    """``A`` of 3.24, ``edot = A e``: ``-gamma B Lambda Lambda_hat^-1 K B^-1``."""
    k = kappa(r, eps)
    return -gamma * b @ np.diag(np.asarray(lam) / np.asarray(lambda_hat) * k) @ np.linalg.inv(b)


def error_dynamics_eigenvalues(
    lam: np.ndarray, lambda_hat: np.ndarray, r: np.ndarray, gamma: float, eps: float
) -> np.ndarray:
    """The eigenvalues 3.24 gives in closed form: ``-gamma (lambda_i/lambda_hat_i) kappa_ii``."""
    return -gamma * np.asarray(lam) / np.asarray(lambda_hat) * kappa(r, eps)


def perturbed_coefficient(
    b: np.ndarray, noise: np.ndarray, r: np.ndarray, eps: float
) -> np.ndarray:
    """The coefficient of ``lambda_hat_i`` in 3.27 divided by ``-gamma``:
    ``kappa_ii - (B^-1 n~)_i g(r_i, eps)``. A constant perturbation ``n~`` drives
    ``lambda_hat_i`` to infinity exponentially exactly where this is negative.

    (The bullet under 3.27 states the threshold as ``lambda_ii kappa_ii``; the equation
    itself gives ``kappa_ii``, the ``Lambda K`` term being a constant forcing. The two
    agree only at ``lambda_ii = 1``; docs/control.md.)"""
    nu = np.linalg.solve(b, np.asarray(noise, dtype=float))
    return kappa(r, eps) - nu * protected_inverse(r, eps)


# --- the hexacopter projection h(e) (3.40) ----------------------------------------------
def hexa_e(params: HexacopterParams = HEXA_XL) -> np.ndarray:
    """``E`` of 2.22 for absolute ``omega^2``: 4x6, rows (wdot, pdot, qdot, rdot)."""
    return mixing_matrix(params, formulation="omega_squared")


def candidate_matrix(e_mat: np.ndarray, k: int) -> np.ndarray:
    """The 4x2 matrix ``[E_k, sum_{j!=k} E_j]`` of 3.40 for candidate rotor ``k`` (0-based)."""
    col = e_mat[:, k]
    return np.column_stack([col, e_mat.sum(axis=1) - col])


def solvable_pairs(e_mat: np.ndarray, k: int, rel_tol: float = 1e-9) -> list[tuple[int, int]]:
    """The pairs of rows (of the 6 = C(4,2)) for which 3.40's 2x2 system is solvable for
    candidate ``k`` (0-based): table 3.1 has 2 for rotors 1 and 4, 3 for the others."""
    m = candidate_matrix(e_mat, k)
    scale = float(np.max(np.abs(m))) ** 2
    return [
        (a, b)
        for a, b in combinations(range(4), 2)
        if abs(np.linalg.det(m[[a, b], :])) > rel_tol * scale
    ]


@dataclass(frozen=True)
class Projection:
    """What ``h(e)`` found: ``rotor`` (0-based) is the most likely deviant one,
    ``e_u`` the 6-vector of error contributions in the units of ``r`` (``e_uk`` at
    ``rotor``, ``e_un`` elsewhere), and for each candidate the variance of its pairwise
    solutions and its mean ``e_un``."""

    rotor: int
    e_u: np.ndarray
    variance: np.ndarray
    e_un: np.ndarray


def project(e: np.ndarray, e_mat: np.ndarray, tie_rel: float = DEFAULT.tie_rel) -> Projection:
    """``h(e)`` of 3.40/3.41 with the thesis's rule: for every candidate rotor, solve
    each solvable pair of equations for ``(e_uk, e_un)``; the smallest variance of the
    solutions wins, ties (within ``tie_rel`` of the largest variance, as opposite rotors
    give) go to the smallest ``|e_un|``."""
    e = np.asarray(e, dtype=float)
    variance = np.empty(ROTORS)
    e_uk = np.empty(ROTORS)
    e_un = np.empty(ROTORS)
    for k in range(ROTORS):
        m = candidate_matrix(e_mat, k)
        sols = np.array(
            [np.linalg.solve(m[[a, b], :], e[[a, b]]) for a, b in solvable_pairs(e_mat, k)]
        )
        variance[k] = float(np.sum(np.var(sols, axis=0)))
        e_uk[k], e_un[k] = sols.mean(axis=0)
    tol = tie_rel * max(float(np.max(variance)), np.finfo(float).tiny)
    best = float(np.min(variance))
    tied = [k for k in range(ROTORS) if variance[k] <= best + tol]
    k = min(tied, key=lambda j: abs(e_un[j]))
    e_u = np.full(ROTORS, e_un[k])
    e_u[k] = e_uk[k]
    return Projection(k, e_u, variance, e_un)


def project_least_squares(e: np.ndarray, e_mat: np.ndarray) -> Projection:
    """The alternative score of THESIS_GAPS 1.4.4: for every candidate, the least-squares
    fit of all four equations with rows normalised by E's row norms; the smallest
    residual wins, ties to the smallest ``|e_un|``. Unlike the pairwise variance it also
    counts the roll row for rotors 1 and 4, whose solvable pairs omit it."""
    e = np.asarray(e, dtype=float)
    norms = np.linalg.norm(e_mat, axis=1)
    resid = np.empty(ROTORS)
    e_uk = np.empty(ROTORS)
    e_un = np.empty(ROTORS)
    for k in range(ROTORS):
        m = candidate_matrix(e_mat, k) / norms[:, None]
        x, *_ = np.linalg.lstsq(m, e / norms, rcond=None)
        resid[k] = float(np.sum((m @ x - e / norms) ** 2))
        e_uk[k], e_un[k] = x
    tol = DEFAULT.tie_rel * max(float(np.max(resid)), np.finfo(float).tiny)
    best = float(np.min(resid))
    k = min((j for j in range(ROTORS) if resid[j] <= best + tol), key=lambda j: abs(e_un[j]))
    e_u = np.full(ROTORS, e_un[k])
    e_u[k] = e_uk[k]
    return Projection(k, e_u, resid, e_un)


# --- the reconfigured mixer (3.42) ------------------------------------------------------
def reconfigured_mixer(
    e_mat: np.ndarray, lambda_hat: np.ndarray, abandon_below: float = DEFAULT.abandon_below
) -> np.ndarray:
    """``(E Lambda_hat)^+`` of 3.42 (6x4): ``u = mixer @ [wdot, pdot, qdot, rdot]_cmd``.
    A rotor whose estimate is below ``abandon_below`` gets column 0 of ``E Lambda_hat``
    and so row 0 of the mixer (abandoned, 3.4.3)."""
    lh = np.asarray(lambda_hat, dtype=float)
    active = lh >= abandon_below
    mixer = np.zeros((e_mat.shape[1], e_mat.shape[0]))
    # the pseudo-inverse of the active columns alone: an abandoned rotor's row is exactly 0
    mixer[active] = np.linalg.pinv(e_mat[:, active] * lh[active])
    return mixer


# --- one frame of the hexacopter law -----------------------------------------------------
def hexa_step(
    lambda_hat: np.ndarray,
    e_meas: np.ndarray,
    r: np.ndarray,
    e_mat: np.ndarray,
    dt_s: float,
    params: AdaptiveParams = DEFAULT,
    eps: float | None = None,
) -> tuple[np.ndarray, Projection]:
    """One forward-Euler step of 3.41 over ``dt_s`` seconds, clamped to
    ``[lambda_min, lambda_max]``: returns the new estimates and the projection used."""
    eps_v = params.eps() if eps is None else eps
    proj = project(e_meas, e_mat, params.tie_rel)
    rate = lambda_hat_rate(proj.e_u, lambda_hat, r, params.gamma_per_s, eps_v)
    new = np.clip(np.asarray(lambda_hat) + dt_s * rate, params.lambda_min, params.lambda_max)
    return new, proj
