"""One hexagon of a 3D-H meso-structure through one implicit sub-step (scalar form).

Shared by the scalar kernels and, as their fallback, by the vectorised one
(:mod:`h3d_fenicsx.law.kernel_lanes`, which evaluates the same expressions over many
hexagons at once). Everything is compression positive (the meso level).

Hexagon A shown; B is the same with l3, d3, T3. The branch vector at the end of the
sub-step is known (kinematic localisation); the unknown is x = d1 there.
Compatibility (eq. 8) gives sin(alpha) = l2 / (2 x) and d2 = l1 - 2 x cos(alpha), the
contact law (A2) the normal forces, and x solves the balance row (9c) with G2 = T1
(H3D-NOTES §2), ``N2 = N1 cos(alpha) + T1 (1 + sin(alpha))``, exactly:

1. elastic trial: T1 = T1_0 + kt d1 sin(alpha - alpha_0) (A_1 = 0, B_1 = kt d1 of eq.
   A4, the rotation measured by its sine); Newton on (9c) from the explicit predictor
   of the 3x3 system (11) (App. B; second-order accurate, so two evaluations);
2. Coulomb check on the trial forces, |T1| <= tan(phi_g) N1;
3. if violated: xi = sign of the trial tangential force, T1 = xi tan(phi_g) N1 on the
   cone (A_1 = kn xi tan(phi_g), B_1 = 0, the role of C_1 in eq. A4), (9c) solved
   again.

Division count. Newton's step is ``dx = -R / R_x``; R_x holds 1/cos(alpha') and 1/x,
so it is formed multiplied by cos(alpha') (no 1/cos), and 1/x is taken once: two
divisions and one square root per evaluation.
"""

from __future__ import annotations

import math

import numba

_JIT = dict(cache=True, nogil=True, fastmath=False, error_model="numpy")
_JIT_INLINE = dict(_JIT, inline="always")

#: Newton on the balance row stops when the correction of d1 is below this times 2 r_g
#: (about 50 ulps; the force error kn 1e-14 2 r_g is then about 2e-11 of the contact
#: forces at 200 kPa, whose overlaps are about 4e-4 2 r_g).
BALANCE_TOL = 1e-14
#: Newton evaluations allowed per hexagon and sub-step (2 are typical: the predictor
#: is second-order accurate from a balanced state). If the tolerance is not met by
#: then but the correction has stagnated at round-off (below 100 BALANCE_TOL), the
#: iterate is accepted; otherwise the result is NaN (the step is cut back).
BALANCE_MAXIT = 25


@numba.njit(**_JIT_INLINE)
def start_angle(l2, d1):
    """(sin, cos) of a hexagon's opening angle from its state, eq. (8): s = l2 / (2 d1).

    Formed as :func:`balance` forms s' (``0.5 l2 (1 / x)``): at x = d1 the two agree to
    the bit, so that a zero step leaves an unloaded hexagon unloaded (T1' = T1 exactly).
    """
    s = 0.5 * l2 * (1.0 / d1)  # as balance() forms it, so that a zero step keeps it
    return s, math.sqrt(max(1.0 - s * s, 0.0))


@numba.njit(**_JIT_INLINE)
def balance(x, l1n, l2n, d1, s, c, t1, kn, kt, mu, two_r, slide, xi):
    """Balance row (9c) at the end of a sub-step as a function of x = d1 there.

    With s' = l2'/(2 x), c' = sqrt(1 - s'^2) (eq. 8), d2' = l1' - 2 x c',
    N1' = kn (2 r - x), N2' = kn (2 r - d2') (eq. A2) and T1' = T1 + kt d1 sin(alpha' -
    alpha) (elastic) or xi tan(phi_g) N1' (sliding), the residual is
    ``R = kn (2 r - l1') + kn c' (3 x - 2 r) - T1' (1 + s')``.
    Returns ``(R, c' dR/dx, s', c', T1', c' dT1'/dx, bad)``; ``bad`` = s' >= 1.
    """
    ix = 1.0 / x
    sn = 0.5 * l2n * ix
    q = 1.0 - sn * sn
    if q <= 0.0:
        return 0.0, 1.0, sn, 0.0, t1, 0.0, True
    cn = math.sqrt(q)
    if slide:
        tn = xi * mu * kn * (two_r - x)
        txc = -xi * mu * kn * cn
    else:
        ktd = kt * d1
        tn = t1 + ktd * (sn * c - cn * s)
        txc = -ktd * sn * (c * cn + s * sn) * ix
    r = kn * (two_r - l1n) + kn * cn * (3.0 * x - two_r) - tn * (1.0 + sn)
    rxc = (kn * (3.0 * q + (3.0 * x - two_r) * sn * sn * ix) - txc * (1.0 + sn)
           + tn * sn * cn * ix)
    return r, rxc, sn, cn, tn, txc, False


@numba.njit(**_JIT_INLINE)
def solve_balance(x, l1n, l2n, d1, s, c, t1, kn, kt, mu, two_r, slide, xi):
    """Newton on :func:`balance` from the predictor ``x``.

    Returns ``(x, s', c', T1', c' dT1'/dx, c' dR/dx, bad)`` at the last iterate, whose
    correction was below ``BALANCE_TOL 2 r_g`` (the correction is not applied, so that
    the returned values belong to one x); NaN if Newton does not converge.
    """
    tol = BALANCE_TOL * two_r
    for it in range(BALANCE_MAXIT):
        r, rxc, sn, cn, tn, txc, bad = balance(x, l1n, l2n, d1, s, c, t1, kn, kt, mu, two_r,
                                               slide, xi)
        if bad:
            return x, sn, cn, tn, txc, rxc, True
        dx = -r * cn / rxc
        if abs(dx) <= tol or (it == BALANCE_MAXIT - 1 and abs(dx) <= 100.0 * tol):
            return x, sn, cn, tn, txc, rxc, False
        x += dx
    return math.nan, math.nan, math.nan, math.nan, 0.0, 1.0, False


@numba.njit(**_JIT_INLINE)
def predictor(dl1, dl2, d1, s, c, t1, kn, kt, mu, two_r, slide, xi):
    """Explicit first-order d1 at the end of the sub-step: the 3x3 system (11), App. B.

    Elastic: A_1 = 0, B_1 = kt d1; sliding: A_1 = kn xi tan(phi_g), B_1 = 0 (eq. A4);
    rows 1 + 3 of (11) eliminate dd2.
    """
    ikn = 1.0 / kn  # a constant of the call: hoisted out of the loops
    f2 = kn * (two_r - d1) * s - t1 * c  # eq. (9b)
    if slide:
        fp = f2 * ikn
        det = 2.0 * d1 * (c * c + 2.0) + 2.0 * d1 * c * xi * mu * (1.0 + s) - 2.0 * s * fp
    else:
        fp = (f2 - kt * d1 * (1.0 + s)) * ikn
        det = 2.0 * d1 * (c * c + 2.0) - 2.0 * s * fp  # |D| of App. B
    return d1 + (2.0 * d1 * c * dl1 + (2.0 * d1 * s - fp) * dl2) / det


@numba.njit(**_JIT_INLINE)
def hex_step(l1, l2, dl1, dl2, d1, s, c, t1, kn, kt, mu, two_r):
    """One implicit sub-step of a hexagon (module docstring, steps 1-3).

    Returns ``(d1, s, c, T1, sliding, bad, c dR/dx, c dT1/dx)`` at the end of the
    sub-step; the last two feed :func:`hex_dir`. If the geometric limit is hit
    (``bad``), the explicit values are returned (the hexagon opens in any case).
    """
    l1n = l1 + dl1
    l2n = l2 + dl2
    x0 = predictor(dl1, dl2, d1, s, c, t1, kn, kt, mu, two_r, False, 0.0)
    x, sn, cn, tn, txc, rxc, bad = solve_balance(x0, l1n, l2n, d1, s, c, t1, kn, kt, mu,
                                                 two_r, False, 0.0)
    xi = 0.0
    slide = not bad and abs(tn) > mu * kn * (two_r - x)  # Coulomb check on the trial
    if slide:
        xi = 1.0 if tn >= 0.0 else -1.0
        x0 = predictor(dl1, dl2, d1, s, c, t1, kn, kt, mu, two_r, True, xi)
        x, sn, cn, tn, txc, rxc, bad = solve_balance(x0, l1n, l2n, d1, s, c, t1, kn, kt, mu,
                                                     two_r, True, xi)
    if bad:
        x = x0
        sn = 0.5 * l2n * (1.0 / x)
        cn = math.sqrt(max(1.0 - sn * sn, 1e-300))
        tn = xi * mu * kn * (two_r - x) if slide else t1
    return x, sn, cn, tn, slide, bad, rxc, txc


@numba.njit(**_JIT_INLINE)
def hex_dir(slide, x, sn, cn, tn, rxc, txc, d1, s, c, kn, kt, two_r, dl1n, dl2n, dd1, ds, dc,
            dt1):
    """Forward derivative of :func:`hex_step` along one direction (implicit function).

    Inputs: the directional derivatives of the end-of-sub-step branch lengths
    (``dl1n``, ``dl2n``) and of the start state (``dd1, ds, dc, dt1``). Returns those of
    (d1, s, c, T1) at the end: dx = -(dR at fixed x) / (dR/dx), then s', c', T1'.
    """
    ix = 1.0 / x
    icn = 1.0 / cn
    dsx = 0.5 * dl2n * ix  # d s' at fixed x
    dcx = -sn * dsx * icn
    if slide:
        dtx = 0.0
    else:
        dtx = dt1 + kt * (dd1 * (sn * c - cn * s) + d1 * (c * dsx + sn * dc - s * dcx - cn * ds))
    drx = -kn * dl1n + kn * (3.0 * x - two_r) * dcx - dtx * (1.0 + sn) - tn * dsx
    dx = -drx * cn / rxc
    dsn = dsx - sn * dx * ix
    return dx, dsn, -sn * dsn * icn, dtx + txc * icn * dx


@numba.njit(**_JIT_INLINE)
def hex_stress(l1, d1, s, c, t1, kn, two_r):
    """Meso-stress of one hexagon, eq. (17): (contribution to sigma_nn, sigma_tt)."""
    d2 = l1 - 2.0 * d1 * c
    n1 = kn * (two_r - d1)
    n2 = kn * (two_r - d2)
    a = 4.0 * d1 * (n1 * c + t1 * s)  # 4 d1 (N1 cos + T1 sin)
    b = 4.0 * d1 * (n1 * s - t1 * c)
    return a * c + 2.0 * n2 * d2, b * s


@numba.njit(**_JIT_INLINE)
def stress_dir(l1, d1, s, c, t1, kn, two_r, dl1_, dd1, dsk, dck, dt1):
    """Derivative of :func:`hex_stress` along one direction: (D sigma_nn, D sigma_tt)."""
    d2 = l1 - 2.0 * d1 * c
    n1 = kn * (two_r - d1)
    n2 = kn * (two_r - d2)
    dd2 = dl1_ - 2.0 * (dd1 * c + d1 * dck)
    dn1d1 = -kn * dd1 * d1 + n1 * dd1
    tt = (dt1 * d1 + t1 * dd1) * c * s + t1 * d1 * (dck * s + c * dsk)
    g1 = 4.0 * (dn1d1 * c * c + 2.0 * n1 * d1 * c * dck) + 4.0 * tt + 2.0 * (n2 - kn * d2) * dd2
    g2 = 4.0 * (dn1d1 * s * s + 2.0 * n1 * d1 * s * dsk) - 4.0 * tt
    return g1, g2
