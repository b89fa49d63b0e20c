"""Equations of motion of the hexacopter (thesis 2.1-2.17) as a fast plain-float derivative.

Information
-----------
Body state ``s`` (12 floats, SI units; with the rotor speeds, 18 for the full ODE):

    0-2   u, v, w        body-frame velocity of the cg [m/s] (x fwd, y right, z down)
    3-5   p, q, r        body rates [rad/s]
    6-8   x, y, z        earth position, NED [m] (ground at z = 0, altitude = -z)
    9-11  phi, theta, psi  roll, pitch, yaw [rad] (z-y-x, equation 2.5)
    12-17 omega_1..6     rotor speeds [rad/s] (>= 0), full ODE only

The rotor speeds follow the linear lag (2.17) towards a target held over a
step, which has an exact solution; ``f(s, omega, omega_dot, h)`` therefore takes
the rotor speeds and accelerations at the stage time as arguments, and the
plant integrates only the 12 body states with RK4 (``rk4_step``).

Held inputs ``h`` (30 floats, constant over one integration step):

    0-5   steady-state rotor speeds the motors lag towards [rad/s] (full ODE)
    6-11  induced velocity of each rotor [m/s] (solved once per step)
    12-17 effectiveness factor of each rotor (1 nominal, 0 lost)
    18-20 wind velocity, NED [m/s]
    21-23 external body force [N]      (BodyAcceleration events)
    24-26 external body moment [N m]   (AngularAcceleration events)
    27    1.0 if ground contact is to be evaluated, else 0.0
    28-29 unused (0.0)

The derivative is written in plain Python floats with locals: at 1 kHz it is
evaluated 4000 times per emulated second, and numpy on 6-element arrays would
cost more than the arithmetic. ``plant.reference`` holds a numpy version of
the same equations that the tests compare against.
"""

from __future__ import annotations

import hashlib
import importlib
import math
from collections.abc import Callable
from typing import Any

from plant.params import HexacopterParams
from plant.rotor import (
    REGIME_NORMAL,
    REGIME_STOPPED,
    REGIME_VORTEX_RING,
    STOPPED_BELOW_RAD_S,
    VORTEX_RING_FLAG_RATIO,
    VRS_K,
    RotorConstants,
    solve_inflow,
)

STATE_SIZE = 12
FULL_STATE_SIZE = 18
HELD_SIZE = 30
I_U, I_V, I_W, I_P, I_Q, I_R, I_X, I_Y, I_Z, I_PHI, I_THETA, I_PSI = range(12)
I_OMEGA = 12
H_WSS, H_VI, H_EFF, H_WIND, H_FEXT, H_MEXT, H_GROUND = 0, 6, 12, 18, 21, 24, 27

Derivative = Callable[[list[float], list[float], list[float], list[float]], list[float]]


def _lit(x: float) -> str:
    """A float as an exact Python literal."""
    return repr(float(x))


def derivative_source(p: HexacopterParams, with_inflow: bool = False) -> str:
    """Python source of the derivative for ``p``, rotor loop unrolled, geometry folded in.

    With ``with_inflow`` the function also solves each rotor's inflow for the
    state it is given (``deriv(s, om6, omd6, h, v_now, v_prev, regime, reset)``:
    the plant's first-stage evaluation, see ``Hexacopter._prepare``) and stores
    the held value in ``h[6:12]`` before using it.

    Each rotor's arm (l_x, l_y) and spin d are constants, so the six rotor
    blocks are written out with them as literals (terms with a zero arm
    component dropped). This removes the loop, tuple unpacking and
    multiplications by 0 and +-1 from the hot path; ``plant.reference`` states
    the same equations readably and the tests check they agree.
    """
    c = RotorConstants.from_params(p)
    k = {
        "inv_m": _lit(1.0 / p.mass_kg),
        "mg": _lit(p.mass_kg * p.gravity_m_s2),
        "iyy_izz": _lit(p.inertia_yy_kg_m2 - p.inertia_zz_kg_m2),
        "izz_ixx": _lit(p.inertia_zz_kg_m2 - p.inertia_xx_kg_m2),
        "ixx_iyy": _lit(p.inertia_xx_kg_m2 - p.inertia_yy_kg_m2),
        "inv_ixx": _lit(1.0 / p.inertia_xx_kg_m2),
        "inv_iyy": _lit(1.0 / p.inertia_yy_kg_m2),
        "inv_izz": _lit(1.0 / p.inertia_zz_kg_m2),
        "ip": _lit(p.rotor_inertia_kg_m2),
        "dx": _lit(0.5 * p.air_density_kg_m3 * p.body_drag_coeff_x * p.body_drag_area_x_m2),
        "dy": _lit(0.5 * p.air_density_kg_m3 * p.body_drag_coeff_y * p.body_drag_area_y_m2),
        "dz": _lit(0.5 * p.air_density_kg_m3 * p.body_drag_coeff_z * p.body_drag_area_z_m2),
        "R": _lit(c.radius_m),
        "t_tt": _lit(c.t_tt),
        "t_hh": _lit(c.t_hh),
        "t_tp": _lit(c.t_tp),
        "h_p": _lit(c.h_p),
        "h_t": _lit(c.h_t),
        "q_pt": _lit(c.q_pt),
        "q_pp": _lit(c.q_pp),
        "q_d": _lit(c.q_d),
        "p_t": _lit(c.p_t),
        "p_p": _lit(c.p_p),
        "w_stop": _lit(STOPPED_BELOW_RAD_S),
        "mom": _lit(c.mom),
    }
    signature = (
        "s: list[float], om6: list[float], omd6: list[float], h: list[float], "
        "v_now: list[float], v_prev: list[float], regime: list[int], reset: bool"
        if with_inflow
        else "s: list[float], om6: list[float], omd6: list[float], h: list[float]"
    )
    lines = [
        f"def deriv({signature}) -> list[float]:",
        "    u, v, w, pr, qr, rr, _x, _y, z, phi, theta, psi = s",
        "    o0, o1, o2, o3, o4, o5 = om6",
        "    d0, d1, d2, d3, d4, d5 = omd6",
        "    pass" if with_inflow else "    v0, v1, v2, v3, v4, v5 = h[6:12]",
        "    e0, e1, e2, e3, e4, e5 = h[12:18]",
        "    sph = sin(phi); cph = cos(phi); sth = sin(theta); cth = cos(theta)",
        "    sps = sin(psi); cps = cos(psi)",
        "    r00 = cth * cps; r01 = cth * sps; r02 = -sth",
        "    r10 = sph * sth * cps - cph * sps; r11 = sph * sth * sps + cph * cps; r12 = sph * cth",
        "    r20 = cph * sth * cps + sph * sps; r21 = cph * sth * sps - sph * cps; r22 = cph * cth",
        "    wn = h[18]; we = h[19]; wd = h[20]",
        "    if wn == 0.0 and we == 0.0 and wd == 0.0:",
        "        ua = u; va = v; wa = w",
        "    else:",
        "        ua = u - (r00 * wn + r01 * we + r02 * wd)",
        "        va = v - (r10 * wn + r11 * we + r12 * wd)",
        "        wa = w - (r20 * wn + r21 * we + r22 * wd)",
        f"    fx = {k['mg']} * r02 - {k['dx']} * ua * abs(ua) + h[21]",
        f"    fy = {k['mg']} * r12 - {k['dy']} * va * abs(va) + h[22]",
        f"    fz = {k['mg']} * r22 - {k['dz']} * wa * abs(wa) + h[23]",
        "    mx = h[24]; my = h[25]; mz = h[26]",
    ]
    rev = p.reversible_rotor - 1  # index of the reversible rotor, -1: none (the hardware)
    gsum, gdot = [], []
    for i, ((lx, ly), d) in enumerate(zip(p.rotor_positions_m(), p.rotor_spin, strict=True)):
        lx = 0.0 if abs(lx) < 1e-12 else lx
        ly = 0.0 if abs(ly) < 1e-12 else ly
        sign = "+" if d > 0 else "-"
        gsum.append(f" {sign} o{i}")
        gdot.append(f" {sign} d{i}")
        un = f"ua - rr * {_lit(ly)}" if ly else "ua"
        vn = f"va + rr * {_lit(lx)}" if lx else "va"
        up = f"v{i} - wa"
        if ly:
            up += f" - pr * {_lit(ly)}"
        if lx:
            up += f" + qr * {_lit(lx)}"
        mx_arm = f" - {_lit(ly)} * th" if ly else ""
        my_arm = f" + {_lit(lx)} * th" if lx else ""
        mz_arm = ""
        if lx:
            mz_arm += f" + {_lit(lx)} * hy"
        if ly:
            mz_arm += f" - {_lit(ly)} * hx"
        q_sign = "-" if d > 0 else "+"
        kp_sign = "" if d > 0 else "-"
        if with_inflow:
            wh = "wa"
            if ly:
                wh += f" + pr * {_lit(ly)}"
            if lx:
                wh += f" - qr * {_lit(lx)}"
            fast = f"o{i} >= {k['w_stop']} and wh <= 0.0 and vg > 0.0"
            if c.mom <= 0.0:
                fast = "False"
            lines += [
                f"    un = {un}",
                f"    vn = {vn}",
                f"    wh = {wh}",
                "    vh2 = un * un + vn * vn",
                f"    vg = v_now[{i}]",
            ]
            if rev == i:
                # reversed: the mirror image of a forward rotor (z flipped), see below
                lines += [
                    f"    if o{i} <= -{k['w_stop']}:",
                    f"        vg, reg = solve_inflow(rotor_c, -o{i}, vh2, -wh, vg, 1e-4)",
                ]
            lines += [
                f"    {'elif' if rev == i else 'if'} {fast}:",
                "        # climb or hover: Newton from the previous solution (tracking)",
                f"        ut = o{i} * {k['R']}",
                f"        t0 = {k['t_tt']} * ut * ut + {k['t_hh']} * vh2",
                f"        tp = {k['t_tp']} * ut",
                "        for _ in range(8):",
                "            upg = vg - wh",
                "            root = sqrt(vh2 + upg * upg)",
                f"            stp = (t0 - tp * upg - {k['mom']} * vg * root) / ("
                f"-tp - {k['mom']} * (root + vg * upg / root))",
                "            vg -= stp",
                "            if -1e-4 < stp < 1e-4:",
                "                break",
                "        reg = 0",
                f"    elif o{i} >= {k['w_stop']} and vg > 0.0 and {'True' if c.mom > 0 else 'False'}:",
                "        # slow descent: Newton on the vortex-ring curve from the previous",
                "        # solution; anything unusual goes to the general solver",
                f"        ut = o{i} * {k['R']}",
                f"        t0 = {k['t_tt']} * ut * ut + {k['t_hh']} * vh2",
                f"        tp = {k['t_tp']} * ut",
                "        reg = -1",
                "        for _ in range(8):",
                "            thr = t0 - tp * (vg - wh)",
                "            if thr <= 0.0:",
                "                break",
                f"            vhov = sqrt(thr * {_lit(1.0 / c.mom) if c.mom > 0 else '0.0'})",
                "            x = -wh / vhov",
                "            if x <= -2.0:",
                "                break",
                f"            kap = 1.0 + x * ({_lit(VRS_K[0])} + x * ({_lit(VRS_K[1])} + x * ("
                f"{_lit(VRS_K[2])} + x * {_lit(VRS_K[3])})))",
                f"            dkap = {_lit(VRS_K[0])} + x * ({_lit(2 * VRS_K[1])} + x * ("
                f"{_lit(3 * VRS_K[2])} + x * {_lit(4 * VRS_K[3])}))",
                f"            stp = (vg - vhov * kap) / (1.0 + (kap - x * dkap) * tp * "
                f"{_lit(0.5 / c.mom) if c.mom > 0 else '0.0'} / vhov)",
                "            vg -= stp",
                "            if -1e-4 < stp < 1e-4:",
                "                thr = t0 - tp * (vg - wh)",
                f"                if thr > 0.0 and vh2 * {k['mom']} < 0.25 * thr:",
                f"                    vhov = sqrt(thr * {_lit(1.0 / c.mom) if c.mom > 0 else '0.0'})",
                "                    if wh < 2.0 * vhov:",
                f"                        reg = {REGIME_VORTEX_RING} if wh > "
                f"{_lit(VORTEX_RING_FLAG_RATIO)} * vhov else {REGIME_NORMAL}",
                "                break",
                "        if reg < 0:",
                f"            vg, reg = solve_inflow(rotor_c, o{i}, vh2, wh, v_now[{i}], 1e-4)",
                "    else:",
                f"        vg, reg = solve_inflow(rotor_c, o{i}, vh2, wh, vg, 1e-4)",
                f"    v_now[{i}] = vg",
                f"    if reg == regime[{i}] and reg != {REGIME_STOPPED} and not reset:",
                f"        v{i} = vg + 0.5 * (vg - v_prev[{i}])",
                "    else:",
                f"        v{i} = vg",
                f"    regime[{i}] = reg",
                f"    h[{6 + i}] = v{i}",
            ]
            un_line, vn_line, up = "", "", f"v{i} - wh"
            up_rev = f"v{i} + wh"
        else:
            un_line, vn_line = f"        un = {un}", f"        vn = {vn}"
            up_rev = f"v{i} + wa"
            if ly:
                up_rev += f" + pr * {_lit(ly)}"
            if lx:
                up_rev += f" - qr * {_lit(lx)}"
        lines += [
            f"    if o{i} >= {k['w_stop']} and e{i} != 0.0:",
            *([un_line, vn_line] if un_line else []),
            f"        ut = o{i} * {k['R']}",
            f"        up = {up}",
            *([] if with_inflow else ["        vh2 = un * un + vn * vn"]),
            f"        th = e{i} * ({k['t_tt']} * ut * ut + {k['t_hh']} * vh2 - {k['t_tp']} * ut * up)",
            f"        kh = e{i} * ({k['h_p']} * up + {k['h_t']} * ut)",
            f"        kp = {kp_sign}e{i} * ({k['p_t']} * ut - {k['p_p']} * up)",
            "        hx = -kh * un",
            "        hy = -kh * vn",
            "        fx += hx",
            "        fy += hy",
            "        fz -= th",
            f"        mx += kp * un{mx_arm}",
            f"        my += kp * vn{my_arm}",
            f"        mz += {q_sign} e{i} * ({k['q_pt']} * up * ut - {k['q_pp']} * up * up"
            f" + {k['q_d']} * (ut * ut + vh2)){mz_arm}",
        ]
        if rev == i:
            # Reversible rotor (NOT THE HARDWARE, HexacopterParams.reversible_rotor): at
            # omega < 0 it is a forward rotor seen in a mirror through the disc plane:
            # the same blade-element loads of |omega| with the axial flow reversed
            # (inflow solved for -w), thrust pushing down (+z), the reaction torque and
            # rolling moment of the opposite spin; the H-force still opposes V_h.
            lines += [
                f"    elif o{i} <= -{k['w_stop']} and e{i} != 0.0:",
                *([un_line, vn_line] if un_line else []),
                f"        ut = -o{i} * {k['R']}",
                f"        up = {up_rev}",
                *([] if with_inflow else ["        vh2 = un * un + vn * vn"]),
                f"        th = e{i} * ({k['t_tt']} * ut * ut + {k['t_hh']} * vh2 - {k['t_tp']} * ut * up)",
                f"        kh = e{i} * ({k['h_p']} * up + {k['h_t']} * ut)",
                f"        kp = {'-' if kp_sign == '' else ''}e{i} * ({k['p_t']} * ut - {k['p_p']} * up)",
                "        hx = -kh * un",
                "        hy = -kh * vn",
                "        fx += hx",
                "        fy += hy",
                "        fz += th",
                f"        mx += kp * un{mx_arm.replace(' - ', ' + ', 1) if ly else ''}",
                f"        my += kp * vn{my_arm.replace(' + ', ' - ', 1) if lx else ''}",
                f"        mz += {'+' if q_sign == '-' else '-'} e{i} * ({k['q_pt']} * up * ut"
                f" - {k['q_pp']} * up * up + {k['q_d']} * (ut * ut + vh2)){mz_arm}",
            ]
    lines += [
        f"    gsum = {''.join(gsum)}",
        f"    gdot = {''.join(gdot)}",
        f"    mx -= {k['ip']} * qr * gsum",
        f"    my += {k['ip']} * pr * gsum",
        f"    mz -= {k['ip']} * gdot",
        "    if h[27] != 0.0:",
        "        fx, fy, fz, mx, my, mz = ground(",
        "            u, v, w, pr, qr, rr, z, r00, r01, r02, r10, r11, r12, r20, r21, r22,",
        "            fx, fy, fz, mx, my, mz)",
        "    t1 = qr * sph + rr * cph",
    ]
    if p.inertia_xy_kg_m2 == 0.0:  # principal body axes (the intact airframe)
        rot = [
            f"        (mx + {k['iyy_izz']} * qr * rr) * {k['inv_ixx']},",
            f"        (my + {k['izz_ixx']} * pr * rr) * {k['inv_iyy']},",
            f"        (mz + {k['ixx_iyy']} * pr * qr) * {k['inv_izz']},",
        ]
    else:
        # J_xy != 0 (after an arm drop): J omega_dot = M - omega x (J omega), with
        # J = [[Ixx, Jxy, 0], [Jxy, Iyy, 0], [0, 0, Izz]]
        ixx, iyy, izz, jxy = (
            p.inertia_xx_kg_m2,
            p.inertia_yy_kg_m2,
            p.inertia_zz_kg_m2,
            p.inertia_xy_kg_m2,
        )
        det = ixx * iyy - jxy * jxy
        lines += [
            f"    hwx = {_lit(ixx)} * pr + {_lit(jxy)} * qr",
            f"    hwy = {_lit(jxy)} * pr + {_lit(iyy)} * qr",
            f"    hwz = {_lit(izz)} * rr",
            "    tx = mx - (qr * hwz - rr * hwy)",
            "    ty = my - (rr * hwx - pr * hwz)",
            "    tz = mz - (pr * hwy - qr * hwx)",
        ]
        rot = [
            f"        ({_lit(iyy / det)} * tx - {_lit(jxy / det)} * ty),",
            f"        ({_lit(ixx / det)} * ty - {_lit(jxy / det)} * tx),",
            f"        tz * {_lit(1.0 / izz)},",
        ]
    lines += [
        "    return [",
        f"        fx * {k['inv_m']} + v * rr - w * qr,",
        f"        fy * {k['inv_m']} - u * rr + w * pr,",
        f"        fz * {k['inv_m']} + u * qr - v * pr,",
        *rot,
        "        r00 * u + r10 * v + r20 * w,",
        "        r01 * u + r11 * v + r21 * w,",
        "        r02 * u + r12 * v + r22 * w,",
        "        pr + t1 * sth / cth,",
        "        qr * cph - rr * sph,",
        "        t1 / cth,",
        "    ]",
    ]
    return "\n".join(lines) + "\n"


def _make_ground(p: HexacopterParams) -> Callable[..., tuple[float, ...]]:
    """Ground reaction at the feet: spring-damper normal force, regularised Coulomb friction."""
    feet = tuple(p.leg_feet_m)
    k_gnd = p.ground_stiffness_n_per_m
    c_gnd = p.ground_damping_n_s_per_m
    mu_gnd = p.ground_friction_coeff
    slip = p.ground_friction_slip_m_s

    def ground(
        u: float, v: float, w: float, pr: float, qr: float, rr: float, z: float,
        r00: float, r01: float, r02: float, r10: float, r11: float, r12: float,
        r20: float, r21: float, r22: float,
        fx: float, fy: float, fz: float, mx: float, my: float, mz: float,
    ) -> tuple[float, float, float, float, float, float]:  # fmt: skip
        # typed: compiled, the arithmetic below is on C doubles, not boxed floats
        for fbx, fby, fbz in feet:
            # foot position in earth z, and foot velocity (body) = V + Omega x r
            zf = z + r02 * fbx + r12 * fby + r22 * fbz
            if zf > 0.0:
                vbx = u + qr * fbz - rr * fby
                vby = v + rr * fbx - pr * fbz
                vbz = w + pr * fby - qr * fbx
                ve_x = r00 * vbx + r10 * vby + r20 * vbz
                ve_y = r01 * vbx + r11 * vby + r21 * vbz
                ve_z = r02 * vbx + r12 * vby + r22 * vbz
                n = k_gnd * zf + c_gnd * ve_z
                if n > 0.0:
                    sp = math.sqrt(ve_x * ve_x + ve_y * ve_y)
                    scale = mu_gnd * n / (sp if sp > slip else slip)
                    gx, gy, gz = -scale * ve_x, -scale * ve_y, -n
                    bx = r00 * gx + r01 * gy + r02 * gz
                    by = r10 * gx + r11 * gy + r12 * gz
                    bz = r20 * gx + r21 * gy + r22 * gz
                    fx += bx
                    fy += by
                    fz += bz
                    mx += fby * bz - fbz * by
                    my += fbz * bx - fbx * bz
                    mz += fbx * by - fby * bx
        return fx, fy, fz, mx, my, mz

    return ground


_MODULE_HEADER = """\
\"\"\"Generated by plant.dynamics ({what}); do not edit.\"\"\"
# bound after loading: ground {ground}
# rotor_c {rotor}

from __future__ import annotations

from math import cos, sin, sqrt
from typing import Any

ground: Any = None
solve_inflow: Any = None
rotor_c: Any = None


"""


def derivative_module_source(p: HexacopterParams, with_inflow: bool = False) -> str:
    """``derivative_source(p, with_inflow)`` as a whole module.

    The module imports ``sin``, ``cos`` and ``sqrt`` and has three globals the
    plant binds after loading it (``ground``, ``solve_inflow``, ``rotor_c``);
    its text names the values those globals are made from (feet, ground
    constants, rotor constants), so equal text means an equal function once
    bound. The plant runs this text with ``exec``, or, when ``accel`` has
    compiled the very same text (``specialised_module_name``), the compiled
    module.
    """
    what = "derivative with inflow" if with_inflow else "derivative"
    ground = (
        tuple(p.leg_feet_m),
        p.ground_stiffness_n_per_m,
        p.ground_damping_n_s_per_m,
        p.ground_friction_coeff,
        p.ground_friction_slip_m_s,
    )
    rotor = RotorConstants.from_params(p)
    return _MODULE_HEADER.format(what=what, ground=repr(ground), rotor=repr(rotor)) + (
        derivative_source(p, with_inflow)
    )


def rk4_module_source() -> str:
    """``_rk4_source(STATE_SIZE)`` as a whole module (no parameters in it)."""
    return (
        '"""Generated by plant.dynamics (unrolled RK4 step); do not edit."""\n\n'
        "from __future__ import annotations\n\nfrom collections.abc import Callable\n\n"
        "Derivative = Callable[[list[float], list[float], list[float], list[float]], list[float]]\n\n\n"
        + _rk4_source(STATE_SIZE)
    )


def specialised_module_name(source: str) -> str:
    """The module name under which ``accel`` stores a compiled ``source``."""
    return "hexamac_gen_" + hashlib.sha256(source.encode()).hexdigest()[:20]


def _load_module(source: str, filename: str) -> dict[str, Any]:
    """The namespace of ``source``: the compiled module of exactly this text if the
    ``accel`` build has one (its finder serves it), else the text run by ``exec``."""
    try:
        return vars(importlib.import_module(specialised_module_name(source)))
    except ImportError:
        namespace: dict[str, Any] = {"__name__": filename}
        exec(compile(source, filename, "exec"), namespace)  # noqa: S102
        return namespace


def make_derivative(p: HexacopterParams) -> Derivative:
    """Build ``f(s, omega, omega_dot, h) -> ds/dt`` for parameters ``p``.

    The function is ``derivative_source(p)``: plain floats, locals and literals
    only (compiled by mypyc when the ``accel`` build holds it).
    """
    ns = _load_module(derivative_module_source(p), "<plant.dynamics.deriv>")
    ns["ground"] = _make_ground(p)
    return ns["deriv"]  # type: ignore[no-any-return]


def make_derivative_with_inflow(p: HexacopterParams) -> Callable[..., list[float]]:
    """Build the first-stage derivative that also solves the inflow (``with_inflow``)."""
    ns = _load_module(derivative_module_source(p, True), "<plant.dynamics.deriv_inflow>")
    ns["ground"] = _make_ground(p)
    ns["solve_inflow"] = solve_inflow
    ns["rotor_c"] = RotorConstants.from_params(p)
    return ns["deriv"]  # type: ignore[no-any-return]


def _rk4_source(n: int) -> str:
    """Source of an RK4 step for an n-element state, written out element by element
    (no zip or per-element iteration in the hot path)."""
    idx = range(n)

    def names(prefix: str) -> str:
        return ", ".join(f"{prefix}{i}" for i in idx)

    def stage(scale: str, k: str) -> str:
        return "[" + ", ".join(f"s{i} + {scale} * {k}{i}" for i in idx) + "]"

    final = ", ".join(f"s{i} + sixth * (a{i} + 2.0 * (b{i} + c{i}) + d{i})" for i in idx)
    return (
        "\n".join(
            [
                # f typed (not Any): the stage results are then native floats in the
                # compiled step, not boxed objects with generic arithmetic
                "def rk4_step(f: Derivative, s: list[float], k1: list[float], om_mid: list[float],"
                " omd_mid: list[float], om_end: list[float], omd_end: list[float],"
                " h: list[float], dt: float) -> list[float]:",
                "    hd = 0.5 * dt",
                f"    {names('s')} = s",
                f"    {names('a')} = k1",
                f"    {names('b')} = f({stage('hd', 'a')}, om_mid, omd_mid, h)",
                f"    {names('c')} = f({stage('hd', 'b')}, om_mid, omd_mid, h)",
                f"    {names('d')} = f({stage('dt', 'c')}, om_end, omd_end, h)",
                "    sixth = dt / 6.0",
                f"    return [{final}]",
            ]
        )
        + "\n"
    )


def _compile_rk4() -> Callable[..., list[float]]:
    return _load_module(rk4_module_source(), "<plant.dynamics.rk4_step>")["rk4_step"]  # type: ignore[no-any-return]


_rk4_compiled = _compile_rk4()


def rk4_step(
    f: Derivative,
    s: list[float],
    k1: list[float],
    om_mid: list[float],
    omd_mid: list[float],
    om_end: list[float],
    omd_end: list[float],
    h: list[float],
    dt: float,
) -> list[float]:
    """One classical Runge-Kutta step of ``dt`` seconds of the 12 body states.

    ``k1`` is f at the start of the step; the rotor speeds and accelerations at
    the middle and end of the step come from the exact solution of the linear
    motor lag (``motor_lag_exact``), so the stages see the same rotor speeds
    RK4 would give them, without integrating them numerically. (Thin wrapper
    of an unrolled version; the plant calls that directly as ``RK4_STEP``.)
    """
    return _rk4_compiled(f, s, k1, om_mid, omd_mid, om_end, omd_end, h, dt)


RK4_STEP = _rk4_compiled
"""The unrolled RK4 step itself (same signature as ``rk4_step``)."""


def motor_lag_exact(
    om0: list[float], om_ss: list[float], t_s: float, tau_s: float
) -> tuple[list[float], list[float]]:
    """Exact solution of domega/dt = (omega_ss - omega) / tau (2.17) after ``t_s`` seconds.

    Returns (rotor speeds [rad/s], rotor accelerations [rad/s^2]).
    """
    decay = math.exp(-t_s / tau_s)
    inv_tau = 1.0 / tau_s
    om = [ss + (o - ss) * decay for o, ss in zip(om0, om_ss, strict=False)]
    return om, [(ss - o) * inv_tau for o, ss in zip(om, om_ss, strict=False)]


def full_state_derivative(p: HexacopterParams) -> Callable[[list[float], list[float]], list[float]]:
    """``g(s18, h) -> ds18/dt``: the 12 body states plus the six rotor speeds (2.17).

    The model as one ODE, for integrators such as scipy's ``solve_ivp``.
    """
    f = make_derivative(p)
    inv_tau = 1.0 / p.motor_time_constant_s

    def g(s18: list[float], h: list[float]) -> list[float]:
        om = list(s18[12:18])
        omd = [(ss - o) * inv_tau for o, ss in zip(om, h[0:6], strict=False)]
        return f(list(s18[:12]), om, omd, h) + omd

    return g
