"""Numba kernel of the 3D-H law: batched update of quadrature points x meso-structures.

Imports only numpy, numba and math (no DOLFINx), so it runs on any Python with numba.
Equation numbers are those of Xiong, Nicot & Yin (2017); corrections and conventions
follow H3D-NOTES (§2: G2 = T1, the 3x3 system (11) solved each increment with the
contact law applied directly; §4: signs, localisation, volume, buckling).

Signs. The FE side is tension positive; the meso level is compression positive
(positive normal forces push grains apart, contracting strain shortens branches). The
conversion happens in ONE function, :func:`to_meso_sign`, applied to the strain
increment at the kernel entry and to the averaged stress at the exit. Everything in
between (``ec`` = compression-positive strain increment, ``eps_v`` = compression-positive
volumetric strain, meso-stresses, forces) is compression positive. The tangent is the
derivative of the compression-positive stress with respect to the compression-positive
increment, which equals the FE tangent because the two sign changes cancel.

State layout per point (float64, contiguous):
    ``[0]`` eps_v, the sum of the compression-positive volumetric increments,
    ``[1:7]`` total strain (Mandel, tension positive, the sum of the increments),
    ``[7]`` the point's initial void ratio e0 and ``[8]`` its initial meso-structure
    volume V_d12(alpha0) (eq. 18), so that the initial state may vary from point to
    point (a void-ratio field); both are constants of the point, copied unchanged,
    then ``NF = 12`` doubles per meso-structure k at ``NX + NF k``:
    ``l1 l2 l3`` (branch vector along n, t, w), ``d1 sA cA T1`` (hexagon A: distance
    of contact 1, sin/cos of its opening angle alpha1, tangential force of contact 1),
    ``d3 sB cB T3`` (hexagon B alike), ``status`` (bit flags, stored as a double).
    Derived, never stored (so they hold by construction): ``d2 = l1 - 2 d1 cA``,
    ``d4 = l1 - 2 d3 cB`` (compatibility, eq. 8, along n) and ``N_i = kn (2 r_g - d_i)``
    (contact law eq. A2). ``sA``, ``sB`` are stored and equal ``l2 / (2 d1)``,
    ``l3 / (2 d3)`` (eq. 8 across n) because the sub-step computes them so.

With the renewal ``turnover`` (:func:`renewal_kernel`) a block follows the
meso-structures at ``wofs = NX + NF K``: the per-point weight of each meso-structure (K
doubles; they replace the set's weights in the average (16)) and the total strain at the
last renewal (6, Mandel, tension positive). The published law has no such block
(``wofs = 0`` selects the set's weights: the same arithmetic, bit for bit).

Status bits: 1/2 hexagon A/B buckled, 4/8 A/B flagged (would buckle, event mode),
16/32 A/B sliding (contact 1/3 plastic in the last sub-step of the step). With
``meso`` buckling both hexagons always get the same buckled and flagged bits.

Integration of one sub-step of a hexagon (A shown; B is the same with l3, d3, T3). The
branch vector at the end of the sub-step is known (kinematic localisation); the
unknown is d1 there, x. Compatibility (eq. 8) gives sin(alpha) = l2 / (2 x) and
d2 = l1 - 2 x cos(alpha), the contact law (A2) the normal forces, and x solves the
balance row (9c) with G2 = T1, ``N2 = N1 cos(alpha) + T1 (1 + sin(alpha))``, exactly
(implicit sub-step; see :func:`_balance`):
    1. elastic trial: T1 = T1_0 + kt d1 sin(alpha - alpha_0) (A_1 = 0, B_1 = kt d1 of
       eq. A4, the rotation measured by its sine); Newton on (9c) from the explicit
       predictor of the 3x3 system (11) (second-order accurate, so about two
       iterations);
    2. Coulomb check on the trial forces, |T1| <= tan(phi_g) N1;
    3. if violated: xi = sign of the trial tangential force, T1 = xi tan(phi_g) N1 on
       the cone (A_1 = kn xi tan(phi_g), B_1 = 0, the role of C_1 in eq. A4) and (9c)
       solved again.
An explicit update of (11) instead lets (9c) drift at first order: N2 is a small
difference of large terms, and with one sub-step per 1e-4 axial strain its median error
was 18-20 %, which moved the post-peak curve by about 16 % of the peak (report,
section 3). With the implicit sub-step one sub-step per increment is converged.

Tangent (``with_tangent``): forward-mode differentiation. Every state variable carries
its 6 derivatives with respect to the step's compression-positive Mandel increment,
propagated through each sub-step along the branch taken (elastic or plastic, xi
fixed) by the implicit function theorem on (9c) (:func:`_hex_dir`), including the
dependence of dl_i on the current l_i, then through the meso-stress (17), the average
(16) and the volume V_m = V0 J (V0 = V_d12(alpha0) of the point), J = exp(-eps_v):
d(1/V_m)/d ec_q = 1/V_m for q < 3. It is the exact derivative of the returned stress
within a regime (fixed sliding and buckling pattern). The fast kernel of
the normal projection, :func:`update_kernel_normal`, carries the same derivatives as
scalars with respect to the local normal strains (see there); the general
:func:`update_kernel` carries six per variable. Both give the same numbers.

Compilation: ``cache=True`` writes the compiled kernels next to this file; under MPI,
where several ranks may compile at once, set ``NUMBA_CACHE_DIR`` (e.g. per rank or
prewarmed) to avoid races. ``fastmath`` is off for reproducibility.
"""

from __future__ import annotations

import math
import types

import numba
import numpy as np

#: Per-point extra doubles before the meso-structures: eps_v, total strain (6), e0, V0.
NX = 9
#: Offsets of the point's initial void ratio and initial meso-structure volume.
E0, V0 = 7, 8
#: Doubles of state per meso-structure.
NF = 12
#: Field offsets within a meso-structure.
L1, L2, L3, D1, SA, CA, T1, D3, SB, CB, T3, ST = range(12)
#: Status bits.
BUCKLED_A, BUCKLED_B, FLAG_A, FLAG_B, SLIDE_A, SLIDE_B = 1, 2, 4, 8, 16, 32
#: Version of the state layout above (checkpoints record it and refuse another).
STATE_LAYOUT = ("h3d-v2: NX=9 (eps_v, strain, e0, V0), "
                "NF=12 (l1 l2 l3 d1 sA cA T1 d3 sB cB T3 status)")

_SQRT1_2 = 1.0 / math.sqrt(2.0)
_JIT = dict(cache=True, nogil=True, fastmath=False, error_model="numpy")
#: Small helpers are inlined at the Numba IR level (scalars stay in registers).
_JIT_INLINE = dict(_JIT, inline="always")


@numba.njit(**_JIT)
def to_meso_sign(x):
    """The one sign conversion: FE side (tension +) <-> meso level (compression +)."""
    return -x


#: Newton on the balance row stops when the correction of d1 is below this times 2 r_g
#: (about 50 ulps; the force error kn 1e-14 2 r_g is then about 2e-11 of the contact
#: forces at 200 kPa, whose overlaps are about 4e-4 2 r_g).
BALANCE_TOL = 1e-14
#: Newton iterations allowed per hexagon and sub-step (2 are typical: the explicit
#: predictor is second-order accurate from a balanced state). If the tolerance is not
#: met by then but the correction has stagnated at round-off (below 100 BALANCE_TOL),
#: the iterate is accepted; otherwise the result is NaN.
BALANCE_MAXIT = 25


@numba.njit(**_JIT_INLINE)
def _balance(x, l1n, l2n, d1, s, c, t1, kn, kt, mu, two_r, slide, xi):
    """Balance row (9c) at the end of a sub-step as a function of x = d1 there.

    With s' = l2'/(2 x), c' = sqrt(1 - s'^2) (compatibility, eq. 8), d2' = l1' - 2 x c',
    N1' = kn (2 r - x), N2' = kn (2 r - d2') (eq. A2) and T1' = T1 + kt d1 sin(alpha' -
    alpha) (elastic: the rotation increment measured by its sine, exact to third order)
    or xi tan(phi_g) N1' (sliding), the residual is
    ``R = N2' - N1' c' - T1' (1 + s') = kn (2 r - l1') + kn c' (3 x - 2 r) - T1' (1 + s')``.
    Returns ``(R, dR/dx, s', c', T1', dT1'/dx, bad)``; ``bad`` = geometric limit s' >= 1.
    """
    sn = 0.5 * l2n / x
    q = 1.0 - sn * sn
    if q <= 0.0:
        return 0.0, 1.0, sn, 0.0, t1, 0.0, True
    cn = math.sqrt(q)
    if slide:
        tn = xi * mu * kn * (two_r - x)
        tx = -xi * mu * kn
    else:
        tn = t1 + kt * d1 * (sn * c - cn * s)
        tx = -kt * d1 * sn * (c + s * sn / cn) / x
    r = kn * (two_r - l1n) + kn * cn * (3.0 * x - two_r) - tn * (1.0 + sn)
    rx = kn * (3.0 * cn + (3.0 * x - two_r) * sn * sn / (cn * x)) - tx * (1.0 + sn) + tn * sn / x
    return r, rx, sn, cn, tn, tx, False


@numba.njit(**_JIT_INLINE)
def _solve_balance(x, l1n, l2n, d1, s, c, t1, kn, kt, mu, two_r, slide, xi):
    """Newton on :func:`_balance` from the predictor ``x``.

    Returns ``(x, s', c', T1', dT1'/dx, dR/dx, bad)`` at the last iterate, whose
    correction was below ``BALANCE_TOL 2 r_g`` (the correction is not applied, so that
    the returned values belong to one x); NaN if Newton does not converge (the
    caller's step then fails and is cut back).
    """
    tol = BALANCE_TOL * two_r
    for it in range(BALANCE_MAXIT):
        r, rx, sn, cn, tn, tx, bad = _balance(x, l1n, l2n, d1, s, c, t1, kn, kt, mu, two_r,
                                              slide, xi)
        if bad:
            return x, sn, cn, tn, tx, rx, True
        dx = -r / rx
        if abs(dx) <= tol or (it == BALANCE_MAXIT - 1 and abs(dx) <= 100.0 * tol):
            return x, sn, cn, tn, tx, rx, False
        x += dx
    return math.nan, math.nan, math.nan, math.nan, 0.0, 1.0, False


@numba.njit(**_JIT_INLINE)
def _predictor(dl1, dl2, d1, s, c, t1, kn, kt, mu, two_r, slide, xi):
    """Explicit first-order d1 at the end of the sub-step: the 3x3 system (11), App. B.

    Elastic: A_1 = 0, B_1 = kt d1; sliding: A_1 = kn xi tan(phi_g), B_1 = 0 (eq. A4);
    rows 1 + 3 of (11) eliminate dd2.
    """
    f2 = kn * (two_r - d1) * s - t1 * c  # eq. (9b)
    if slide:
        fp = f2 / kn
        det = 2.0 * d1 * (c * c + 2.0) + 2.0 * d1 * c * xi * mu * (1.0 + s) - 2.0 * s * fp
    else:
        fp = (f2 - kt * d1 * (1.0 + s)) / kn
        det = 2.0 * d1 * (c * c + 2.0) - 2.0 * s * fp  # |D| of App. B
    return d1 + (2.0 * d1 * c * dl1 + (2.0 * d1 * s - fp) * dl2) / det


@numba.njit(**_JIT_INLINE)
def _hex_step(l1, l2, dl1, dl2, d1, s, c, t1, kn, kt, mu, two_r):
    """One implicit sub-step of a hexagon (module docstring, steps 1-3).

    Returns ``(d1, s, c, T1, sliding, bad, dR/dx, dT1/dx)`` at the end of the
    sub-step; the last two feed :func:`_hex_dir`. If the geometric limit is hit
    (``bad``), the explicit values are returned (the hexagon opens in any case).
    """
    l1n = l1 + dl1
    l2n = l2 + dl2
    x0 = _predictor(dl1, dl2, d1, s, c, t1, kn, kt, mu, two_r, False, 0.0)
    x, sn, cn, tn, tx, rx, bad = _solve_balance(x0, l1n, l2n, d1, s, c, t1, kn, kt, mu, two_r,
                                                False, 0.0)
    xi = 0.0
    slide = not bad and abs(tn) > mu * kn * (two_r - x)  # Coulomb check on the trial
    if slide:
        xi = 1.0 if tn >= 0.0 else -1.0
        x0 = _predictor(dl1, dl2, d1, s, c, t1, kn, kt, mu, two_r, True, xi)
        x, sn, cn, tn, tx, rx, bad = _solve_balance(x0, l1n, l2n, d1, s, c, t1, kn, kt, mu,
                                                    two_r, True, xi)
    if bad:
        x = x0
        sn = 0.5 * l2n / x
        cn = math.sqrt(max(1.0 - sn * sn, 1e-300))
        tn = xi * mu * kn * (two_r - x) if slide else t1
    return x, sn, cn, tn, slide, bad, rx, tx


@numba.njit(**_JIT_INLINE)
def _hex_dir(slide, x, sn, cn, tn, rx, tx, d1, s, c, kn, kt, two_r, dl1n, dl2n, dd1, ds, dc,
             dt1):
    """Forward derivative of :func:`_hex_step` along one direction (implicit function).

    Inputs: the directional derivatives of the end-of-sub-step branch lengths
    (``dl1n``, ``dl2n``) and of the start state (``dd1, ds, dc, dt1``). Returns those of
    (d1, s, c, T1) at the end: dx = -(dR at fixed x) / (dR/dx), then s', c', T1'.
    """
    dsx = 0.5 * dl2n / x  # d s' at fixed x
    dcx = -sn * dsx / cn
    if slide:
        dtx = 0.0
    else:
        dtx = dt1 + kt * (dd1 * (sn * c - cn * s) + d1 * (c * dsx + sn * dc - s * dcx - cn * ds))
    drx = -kn * dl1n + kn * (3.0 * x - two_r) * dcx - dtx * (1.0 + sn) - tn * dsx
    dx = -drx / rx
    dsn = dsx - sn * dx / x
    return dx, dsn, -sn * dsn / cn, dtx + tx * dx


@numba.njit(**_JIT)
def _hex_step_rows(l1, l2, dl1, dl2, d1, s, c, t1, kn, kt, mu, two_r, with_tangent, w, rl2,
                   rdl2, rd1, rs, rc, rt1):
    """:func:`_hex_step`, and (``with_tangent``) the derivative rows of ``w`` in place.

    ``w`` rows (general kernel): 0 l1, ``rl2`` l2, 11 dl1, ``rdl2`` dl2 (read), and
    ``rd1, rs, rc, rt1`` the hexagon's d1, s, c, T1 (overwritten), six directions each.
    """
    x, sn, cn, tn, slide, bad, rx, tx = _hex_step(l1, l2, dl1, dl2, d1, s, c, t1, kn, kt, mu,
                                                 two_r)
    if with_tangent:
        for k in range(6):
            w[rd1, k], w[rs, k], w[rc, k], w[rt1, k] = _hex_dir(
                slide, x, sn, cn, tn, rx, tx, d1, s, c, kn, kt, two_r, w[0, k] + w[11, k],
                w[rl2, k] + w[rdl2, k], w[rd1, k], w[rs, k], w[rc, k], w[rt1, k])
    return x, sn, cn, tn, slide, bad


@numba.njit(**_JIT_INLINE)
def _hex_stress(l1, d1, s, c, t1, kn, two_r):
    """Meso-stress of one hexagon, eq. (17): (contribution to sigma_nn, sigma_tt)."""
    d2 = l1 - 2.0 * d1 * c
    n1 = kn * (two_r - d1)
    n2 = kn * (two_r - d2)
    a = 4.0 * d1 * (n1 * c + t1 * s)  # 4 d1 (N1 cos + T1 sin)
    b = 4.0 * d1 * (n1 * s - t1 * c)
    return a * c + 2.0 * n2 * d2, b * s


@numba.njit(**_JIT)
def _hex_stress_d(l1, d1, s, c, t1, kn, two_r, w, rd1, rs, rc, rt1, ds1, ds2):
    """Derivatives of :func:`_hex_stress` into ``ds1[6]``, ``ds2[6]`` (accumulated into ds1)."""
    d2 = l1 - 2.0 * d1 * c
    n1 = kn * (two_r - d1)
    n2 = kn * (two_r - d2)
    for k in range(6):
        dd1 = w[rd1, k]
        dsk = w[rs, k]
        dck = w[rc, k]
        dt1 = w[rt1, k]
        dd2 = w[0, k] - 2.0 * (dd1 * c + d1 * dck)
        dn1 = -kn * dd1
        # sigma_nn = 4 n1 d1 c^2 + 4 t1 d1 c s + 2 n2 d2
        ds1[k] += (4.0 * ((dn1 * d1 + n1 * dd1) * c * c + 2.0 * n1 * d1 * c * dck)
                   + 4.0 * ((dt1 * d1 + t1 * dd1) * c * s + t1 * d1 * (dck * s + c * dsk))
                   + 2.0 * (-kn * dd2 * d2 + n2 * dd2))
        # sigma_tt = 4 n1 d1 s^2 - 4 t1 d1 c s
        ds2[k] = (4.0 * ((dn1 * d1 + n1 * dd1) * s * s + 2.0 * n1 * d1 * s * dsk)
                  - 4.0 * ((dt1 * d1 + t1 * dd1) * c * s + t1 * d1 * (dck * s + c * dsk)))


@numba.njit(**_JIT_INLINE)
def _opening(st, alive_a, alive_b, bad_a, bad_b, l1, d1, ca, d3, cb, two_r, open_tol,
             hexagon_wise, event_mode):
    """Opening check after a sub-step (a normal force would become <= 0, beyond the band).

    Returns ``(st, alive_a, alive_b, gone)``: in event mode the opening hexagons are
    only flagged (the buckled set stays frozen); otherwise they buckle now, and
    ``gone`` tells that the whole meso-structure has (stop integrating it).
    """
    open_a = alive_a and (bad_a or two_r - d1 < open_tol
                          or two_r - (l1 - 2.0 * d1 * ca) < open_tol)
    open_b = alive_b and (bad_b or two_r - d3 < open_tol
                          or two_r - (l1 - 2.0 * d3 * cb) < open_tol)
    if not (open_a or open_b):
        return st, alive_a, alive_b, False
    if not hexagon_wise:
        open_a = alive_a
        open_b = alive_b
    if event_mode:
        if open_a:
            st |= FLAG_A
        if open_b:
            st |= FLAG_B
        return st, alive_a, alive_b, False
    if open_a:
        st |= BUCKLED_A
        alive_a = False
    if open_b:
        st |= BUCKLED_B
        alive_b = False
    return st, alive_a, alive_b, not (alive_a or alive_b)


@numba.njit(**_JIT_INLINE)
def _store(state1, p, b, l1, l2, l3, d1, sa, ca, t1, d3, sb, cb, t3, st):
    """Write one meso-structure's trial state (layout: module docstring)."""
    state1[p, b + L1] = l1
    state1[p, b + L2] = l2
    state1[p, b + L3] = l3
    state1[p, b + D1] = d1
    state1[p, b + SA] = sa
    state1[p, b + CA] = ca
    state1[p, b + T1] = t1
    state1[p, b + D3] = d3
    state1[p, b + SB] = sb
    state1[p, b + CB] = cb
    state1[p, b + T3] = t3
    state1[p, b + ST] = float(st)


def _update_general(deps, state0, stress, tangent, state1, rot, weights, kn, kt, mu, two_r,
                    nsub, with_tangent, event_mode, literal, hexagon_wise, event_tol, wofs):
    """Integrate one step for every point; see the module docstring.

    Args:
        deps: ``[n, 6]`` step strain increments (Mandel, tension positive).
        state0, state1: ``[n, NX + NF K]`` start (read only) and end state.
        stress: ``[n, 6]`` output stress (Mandel, tension positive).
        tangent: ``[n, 6, 6]`` output d stress / d deps (or a dummy if not with_tangent).
        rot: ``[K, 6, 6]`` Mandel rotations of the orientation set; weights: ``[K]``.
        kn, kt, mu, two_r: contact stiffnesses, tan(phi_g), 2 r_g.
        nsub: equal sub-steps of the step (fixed by the caller).
        event_mode: flag openings instead of buckling (buckled set of state0 frozen).
        literal: literal eq. (6) instead of the normal projection.
        hexagon_wise: buckle hexagons separately instead of whole meso-structures.
        event_tol: a contact is open when 2 r_g - d < -event_tol 2 r_g.
        wofs: 0 (the set's weights in the average (16), the published law) or the
            offset of the per-point weights in the state (renewal, :func:`renewal_kernel`).
    """
    n = deps.shape[0]
    nk = weights.shape[0]
    m = state0.shape[1]
    inv_nsub = 1.0 / nsub
    open_tol = -event_tol * two_r
    for p in numba.prange(n):  # points are independent (threads: see update_kernel_threads)
        ec = np.zeros(6)
        sig = np.zeros(6)
        tan = np.zeros((6, 6))
        w = np.zeros((14, 6))
        dsa1 = np.zeros(6)
        dsa2 = np.zeros(6)
        dsb2 = np.zeros(6)
        de = np.zeros((6, 6))
        e = np.zeros(6)
        for j in range(6):
            ec[j] = to_meso_sign(deps[p, j])  # sign conversion: entry
            sig[j] = 0.0
            for q in range(6):
                tan[j, q] = 0.0
        for f in range(m):
            state1[p, f] = state0[p, f]
        for k in range(nk):
            b = NX + NF * k
            st = int(state0[p, b + ST])
            alive_a = (st & BUCKLED_A) == 0
            alive_b = (st & BUCKLED_B) == 0
            if not (alive_a or alive_b):
                continue  # buckled for good: no force, no update
            st &= ~(SLIDE_A | SLIDE_B)
            l1 = state0[p, b + L1]
            l2 = state0[p, b + L2]
            l3 = state0[p, b + L3]
            d1 = state0[p, b + D1]
            sa = state0[p, b + SA]
            ca = state0[p, b + CA]
            t1 = state0[p, b + T1]
            d3 = state0[p, b + D3]
            sb = state0[p, b + SB]
            cb = state0[p, b + CB]
            t3 = state0[p, b + T3]
            # local strain of one sub-step (compression +): e = R ec / nsub
            nrow = 6 if literal else 3
            for i in range(nrow):
                acc = 0.0
                for j in range(6):
                    acc += rot[k, i, j] * ec[j]
                e[i] = acc * inv_nsub
            if with_tangent:
                for i in range(14):
                    for q in range(6):
                        w[i, q] = 0.0
                for i in range(nrow):
                    for q in range(6):
                        de[i, q] = rot[k, i, q] * inv_nsub
            slide_a = False
            slide_b = False
            for _ in range(nsub):
                # kinematic localisation (contraction shortens the branches)
                if literal:
                    e12 = e[5] * _SQRT1_2
                    e13 = e[4] * _SQRT1_2
                    e23 = e[3] * _SQRT1_2
                    dl1 = -(e[0] * l1 + e12 * l2 + e13 * l3)
                    dl2 = -(e12 * l1 + e[1] * l2 + e23 * l3)
                    dl3 = -(e13 * l1 + e23 * l2 + e[2] * l3)
                    if with_tangent:
                        for q in range(6):
                            f12 = de[5, q] * _SQRT1_2
                            f13 = de[4, q] * _SQRT1_2
                            f23 = de[3, q] * _SQRT1_2
                            w[11, q] = -(de[0, q] * l1 + f12 * l2 + f13 * l3 + e[0] * w[0, q]
                                         + e12 * w[1, q] + e13 * w[2, q])
                            w[12, q] = -(f12 * l1 + de[1, q] * l2 + f23 * l3 + e12 * w[0, q]
                                         + e[1] * w[1, q] + e23 * w[2, q])
                            w[13, q] = -(f13 * l1 + f23 * l2 + de[2, q] * l3 + e13 * w[0, q]
                                         + e23 * w[1, q] + e[2] * w[2, q])
                else:  # normal projection: dl_i = (P deps P^T)_ii l_i, current l_i
                    dl1 = -e[0] * l1
                    dl2 = -e[1] * l2
                    dl3 = -e[2] * l3
                    if with_tangent:
                        for q in range(6):
                            w[11, q] = -(de[0, q] * l1 + e[0] * w[0, q])
                            w[12, q] = -(de[1, q] * l2 + e[1] * w[1, q])
                            w[13, q] = -(de[2, q] * l3 + e[2] * w[2, q])
                bad_a = False
                bad_b = False
                if alive_a:
                    d1, sa, ca, t1, slide_a, bad_a = _hex_step_rows(
                        l1, l2, dl1, dl2, d1, sa, ca, t1, kn, kt, mu, two_r, with_tangent,
                        w, 1, 12, D1, SA, CA, T1)
                if alive_b:
                    d3, sb, cb, t3, slide_b, bad_b = _hex_step_rows(
                        l1, l3, dl1, dl3, d3, sb, cb, t3, kn, kt, mu, two_r, with_tangent,
                        w, 2, 13, D3, SB, CB, T3)
                l1 += dl1
                l2 += dl2
                l3 += dl3
                if with_tangent:
                    for q in range(6):
                        w[0, q] += w[11, q]
                        w[1, q] += w[12, q]
                        w[2, q] += w[13, q]
                st, alive_a, alive_b, gone = _opening(
                    st, alive_a, alive_b, bad_a, bad_b, l1, d1, ca, d3, cb, two_r, open_tol,
                    hexagon_wise, event_mode)
                if gone:
                    break
            if alive_a and slide_a:
                st |= SLIDE_A
            if alive_b and slide_b:
                st |= SLIDE_B
            _store(state1, p, b, l1, l2, l3, d1, sa, ca, t1, d3, sb, cb, t3, st)
            # meso-stress (17), local frame, diagonal
            s1 = 0.0
            s2 = 0.0
            s3 = 0.0
            if alive_a:
                a1, s2 = _hex_stress(l1, d1, sa, ca, t1, kn, two_r)
                s1 += a1
            if alive_b:
                b1, s3 = _hex_stress(l1, d3, sb, cb, t3, kn, two_r)
                s1 += b1
            wk = weights[k] if wofs == 0 else state0[p, wofs + k]
            for j in range(6):
                sig[j] += wk * (rot[k, 0, j] * s1 + rot[k, 1, j] * s2 + rot[k, 2, j] * s3)
            if with_tangent:
                for q in range(6):
                    dsa1[q] = 0.0
                    dsa2[q] = 0.0
                    dsb2[q] = 0.0
                if alive_a:
                    _hex_stress_d(l1, d1, sa, ca, t1, kn, two_r, w, D1, SA, CA, T1, dsa1, dsa2)
                if alive_b:
                    _hex_stress_d(l1, d3, sb, cb, t3, kn, two_r, w, D3, SB, CB, T3, dsa1, dsb2)
                for j in range(6):
                    r0 = wk * rot[k, 0, j]
                    r1 = wk * rot[k, 1, j]
                    r2 = wk * rot[k, 2, j]
                    for q in range(6):
                        tan[j, q] += r0 * dsa1[q] + r1 * dsa2[q] + r2 * dsb2[q]
        # volume: V_m = V0 J, J = exp(-eps_v), eps_v compression positive
        eps_v = state0[p, 0] + ec[0] + ec[1] + ec[2]
        state1[p, 0] = eps_v
        for j in range(6):
            state1[p, 1 + j] = state0[p, 1 + j] + deps[p, j]
        inv_vm = math.exp(eps_v) / state0[p, V0]
        for j in range(6):
            sc = sig[j] * inv_vm
            stress[p, j] = to_meso_sign(sc)  # sign conversion: exit
            if with_tangent:
                for q in range(6):
                    # d(-sc)/d(-ec) = d sc / d ec; d(1/V_m)/d ec_q = 1/V_m (q < 3)
                    tangent[p, j, q] = tan[j, q] * inv_vm + (sc if q < 3 else 0.0)


@numba.njit(**_JIT)
def stress_kernel(state, rot, weights, kn, two_r, stress, wofs):
    """Stress (Mandel, tension positive) carried by ``state``: eqs. (17), (16).

    ``wofs``: as in :func:`update_kernel` (0: the set's weights)."""
    n = state.shape[0]
    nk = weights.shape[0]
    for p in range(n):
        sg = np.zeros(6)
        for k in range(nk):
            b = NX + NF * k
            st = int(state[p, b + ST])
            l1 = state[p, b + L1]
            s1 = 0.0
            s2 = 0.0
            s3 = 0.0
            if (st & BUCKLED_A) == 0:
                a1, s2 = _hex_stress(l1, state[p, b + D1], state[p, b + SA], state[p, b + CA],
                                     state[p, b + T1], kn, two_r)
                s1 += a1
            if (st & BUCKLED_B) == 0:
                b1, s3 = _hex_stress(l1, state[p, b + D3], state[p, b + SB], state[p, b + CB],
                                     state[p, b + T3], kn, two_r)
                s1 += b1
            wk = weights[k] if wofs == 0 else state[p, wofs + k]
            for j in range(6):
                sg[j] += wk * (rot[k, 0, j] * s1 + rot[k, 1, j] * s2 + rot[k, 2, j] * s3)
        inv_vm = math.exp(state[p, 0]) / state[p, V0]
        for j in range(6):
            stress[p, j] = to_meso_sign(sg[j] * inv_vm)


@numba.njit(**_JIT)
def fractions_kernel(state, weights, swaps_ab, out, wofs):
    """Per-point status statistics of ``state`` into ``out[n, 5]``, without temporaries.

    Columns: buckled fraction (of hexagons), sliding fraction (meso-structures with a
    live sliding hexagon), flagged fraction (a pending event), weighted mean opening
    angle (deg) of the live hexagons A and of B (NaN if none; pooled between A and B
    when the set holds A/B-swapped copies). Definitions: :meth:`H3DMaterial.quantities`.
    With per-point weights (``wofs > 0``, renewal) the buckled fraction is the weight of
    the pool, ``1 - sum of the weights of the living meso-structures``, and the other
    columns weigh with the per-point weights.
    """
    n = state.shape[0]
    nk = weights.shape[0]
    deg = 180.0 / math.pi
    for p in range(n):
        buck = slide = flag = 0.0
        sa = sb = na = nb = 0.0
        for k in range(nk):
            b = NX + NF * k
            st = int(state[p, b + ST])
            wk = weights[k] if wofs == 0 else state[p, wofs + k]
            if wofs > 0 and (st & (BUCKLED_A | BUCKLED_B)) == (BUCKLED_A | BUCKLED_B):
                continue  # its weight is in the pool (counted below)
            alive_a = (st & BUCKLED_A) == 0
            alive_b = (st & BUCKLED_B) == 0
            if wofs > 0:
                buck += wk
            else:
                buck += 0.5 * wk * ((0.0 if alive_a else 1.0) + (0.0 if alive_b else 1.0))
            if (alive_a and (st & SLIDE_A) != 0) or (alive_b and (st & SLIDE_B) != 0):
                slide += wk
            if (st & (FLAG_A | FLAG_B)) != 0:
                flag += wk
            if alive_a:
                sa += wk * deg * math.atan2(state[p, b + SA], state[p, b + CA])
                na += wk
            if alive_b:
                sb += wk * deg * math.atan2(state[p, b + SB], state[p, b + CB])
                nb += wk
        if wofs > 0:
            # the living weight was summed (meso buckling: no half ones); a pool below
            # 1e-12 is the round-off of the weights' sum, not a loss
            buck = 1.0 - buck
            if buck < 1e-12:
                buck = 0.0
        if swaps_ab:
            sa = sb = sa + sb
            na = nb = na + nb
        out[p, 0] = buck
        out[p, 1] = slide
        out[p, 2] = flag
        out[p, 3] = sa / na if na > 0.0 else math.nan
        out[p, 4] = sb / nb if nb > 0.0 else math.nan


@numba.njit(**_JIT)
def commit_kernel(state, nk):
    """Buckle every flagged hexagon of ``state`` (``nk`` meso-structures per point) in
    place, clear the flags.

    A buckled hexagon no longer slides. Returns the number of meso-structures committed.
    With renewal, a buckled meso-structure's weight goes to the pool by its status
    alone (the pool is what the living ones do not carry, :func:`renewal_kernel`).
    """
    n = state.shape[0]
    total = 0
    for p in range(n):
        for k in range(nk):
            b = NX + NF * k
            st = int(state[p, b + ST])
            flags = st & (FLAG_A | FLAG_B)
            if flags == 0:
                continue
            st = (st | (flags >> 2)) & ~(FLAG_A | FLAG_B)
            if st & BUCKLED_A:
                st &= ~SLIDE_A
            if st & BUCKLED_B:
                st &= ~SLIDE_B
            state[p, b + ST] = float(st)
            total += 1
    return total


@numba.njit(**_JIT)
def pending_kernel(state, nk, counts):
    """``counts[p]`` = flagged (not yet committed) meso-structures at point p."""
    n = state.shape[0]
    for p in range(n):
        c = 0
        for k in range(nk):
            if int(state[p, NX + NF * k + ST]) & (FLAG_A | FLAG_B):
                c += 1
        counts[p] = c


# -- renewal: meso-structures regained as the point is sheared ---------------------------
# Opening-angle domain of eq. (20) (rad), for the inversion at the current void ratio.
_ALPHA_LO = math.radians(45.0)
_ALPHA_HI = math.acos((math.sqrt(7.0 / 3.0) - 1.0) / 2.0)
#: Per-point doubles of the renewal block after the meso-structures: the weights (K),
#: then the total strain at the last renewal (6, Mandel, tension positive).
N_REF = 6


@numba.njit(**_JIT_INLINE)
def _e_of_cos(c):
    """Eq. (20): void ratio of a meso-structure whose opening angle has cosine c."""
    return (-4.0 * c * c * c - 6.0 * c * c + 4.0 * c + 6.0) / math.pi - 1.0


@numba.njit(**_JIT)
def alpha_of_void_ratio(e):
    """Eq. (20) inverted at the void ratio ``e`` (rad; bisection to round-off), clamped
    to the domain [45, 74.71] deg where (20) is a bijection."""
    lo = _ALPHA_LO
    hi = _ALPHA_HI
    if e <= _e_of_cos(math.cos(lo)):
        return lo
    if e >= _e_of_cos(math.cos(hi)):
        return hi
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if _e_of_cos(math.cos(mid)) < e:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


@numba.njit(**_JIT_INLINE)
def _fresh(s, c, delta, two_r):
    """A fresh hexagon, opening angle (sin s, cos c), overlap ``delta`` on contact 1,
    T1 = 0: returns (l1, l2, d1). The balance row (9c) with T1 = 0 gives N2 = N1 cos(alpha),
    so contact 2 has the overlap delta cos(alpha); eq. (8): l1 = d2 + 2 d1 cos(alpha),
    l2 = 2 d1 sin(alpha). With delta = 0 it is the stress-free initial meso-structure."""
    d1 = two_r - delta
    d2 = two_r - delta * c
    return d2 + 2.0 * d1 * c, 2.0 * d1 * s, d1


@numba.njit(**_JIT)
def renewal_kernel(state, rot, w0, nk, gamma, chi, two_r):
    """Renewal ``turnover``, applied in place once per committed load step.

    The drive is the strain increment since the last renewal, ``de`` (compression
    positive, from the total strain and the renewal block's reference), through its
    deviator: ``deq = sqrt(2/3 dev(de) : dev(de))`` and, per meso-structure,
    ``g_k = n_k . dev(de) . n_k`` (row 0 of its Mandel rotation). Both vanish for an
    isotropic increment and are frame invariant. With the pool ``P = 1 - sum of the
    weights w_k of the living meso-structures`` (what buckling lost):

    * gains: ``P`` decreases by ``P min(1, deq / gamma)``, shared over the orientations
      the increment compresses, ``dw_k = gain w0_k <g_k>_+ / sum_j w0_j <g_j>_+``
      (w0: the set's weights, the isotropic measure); an orientation whose
      meso-structure had buckled is reborn as a fresh one (:func:`_fresh`) at the
      opening angle of the current void ratio (eq. 20 read at e) with the overlap
      ``chi`` times the mean overlap of the living contacts, and weight dw_k;
    * turnover: in every living meso-structure a fraction
      ``f = dw_k / (w_k + dw_k) + deq / gamma`` (at most 1) of its population is
      replaced by fresh ones at that angle with its own overlaps: l1, l2, l3 and
      T1, T3 are mixed, ``(1 - f) x + f x_fresh`` (T_fresh = 0), sin/cos follow from
      eq. (8), d1, d3 (the overlaps) are kept; the next step restores (9c).

    Weights stay positive and ``sum w_k + P = 1``. Returns the number of points renewed
    (a non-zero deviatoric drive); the caller re-equilibrates them.
    """
    n = state.shape[0]
    wofs = NX + NF * nk
    rofs = wofs + nk
    total = 0
    g = np.empty(nk)
    dev = np.empty(6)
    for p in range(n):
        for j in range(6):
            dev[j] = to_meso_sign(state[p, 1 + j] - state[p, rofs + j])  # sign: entry
            state[p, rofs + j] = state[p, 1 + j]
        tr3 = (dev[0] + dev[1] + dev[2]) / 3.0
        for j in range(3):
            dev[j] -= tr3
        dd = 0.0
        for j in range(6):
            dd += dev[j] * dev[j]
        deq = math.sqrt(2.0 / 3.0 * dd)
        if not deq > 1e-12 * abs(tr3):
            continue  # no deviator (below it: round-off of an isotropic increment)
        total += 1
        e = (1.0 + state[p, E0]) * math.exp(-state[p, 0]) - 1.0
        alpha = alpha_of_void_ratio(e)
        s_new = math.sin(alpha)
        c_new = math.cos(alpha)
        living = 0.0
        acc = 0.0
        gsum = 0.0
        for k in range(nk):
            b = NX + NF * k
            gk = 0.0
            for j in range(6):
                gk += rot[k, 0, j] * dev[j]
            g[k] = gk
            if gk > 0.0:
                gsum += w0[k] * gk
            if (int(state[p, b + ST]) & BUCKLED_A) == 0:  # meso buckling: both or none
                wk = state[p, wofs + k]
                living += wk
                acc += wk * ((two_r - state[p, b + D1]) + (two_r - state[p, b + D3]))
        pool = max(1.0 - living, 0.0)
        dbar = 0.5 * acc / living if living > 0.0 else 0.0
        rate = min(1.0, deq / gamma)
        gain = pool * rate if gsum > 0.0 else 0.0
        for k in range(nk):
            b = NX + NF * k
            dw = gain * w0[k] * g[k] / gsum if (gain > 0.0 and g[k] > 0.0) else 0.0
            st = int(state[p, b + ST])
            if (st & BUCKLED_A) != 0:
                if dw > 0.0:  # rebirth of an empty orientation
                    l1, l2, d1 = _fresh(s_new, c_new, chi * dbar, two_r)
                    _store(state, p, b, l1, l2, l2, d1, s_new, c_new, 0.0, d1, s_new, c_new,
                           0.0, 0)
                    state[p, wofs + k] = dw
                continue
            wk = state[p, wofs + k]
            f = min(1.0, dw / (wk + dw) + deq / gamma)
            d1 = state[p, b + D1]
            d3 = state[p, b + D3]
            la1, la2, _ = _fresh(s_new, c_new, two_r - d1, two_r)
            lb1, lb3, _ = _fresh(s_new, c_new, two_r - d3, two_r)
            l1 = (1.0 - f) * state[p, b + L1] + f * 0.5 * (la1 + lb1)
            l2 = (1.0 - f) * state[p, b + L2] + f * la2
            l3 = (1.0 - f) * state[p, b + L3] + f * lb3
            sa = min(0.5 * l2 / d1, 0.999999)
            sb = min(0.5 * l3 / d3, 0.999999)
            _store(state, p, b, l1, l2, l3, d1, sa, math.sqrt(1.0 - sa * sa),
                   (1.0 - f) * state[p, b + T1], d3, sb, math.sqrt(1.0 - sb * sb),
                   (1.0 - f) * state[p, b + T3], st)
            state[p, wofs + k] = wk + dw
    return total


# -- fast path: normal projection ---------------------------------------------------------
# With dl_i = -e_i l_i, hexagon A depends on the step's local normal strains only through
# (E_n, E_t) and hexagon B through (E_n, E_w), E = R[k, :3] ec. Forward-mode derivatives
# are then carried as scalars (two directions per hexagon, u = E_n and v = E_t or E_w),
# and chained to the six Mandel components at the end: d sigma / d ec = R^T G R with
# G[i, m] = d sigma_loc_i / d E_m. Same algorithm and results as update_kernel.


@numba.njit(**_JIT_INLINE)
def _stress_dir(l1, d1, s, c, t1, kn, two_r, dl1_, dd1, dsk, dck, dt1):
    """Derivative of :func:`_hex_stress` along one direction: (D sigma_nn, D sigma_tt)."""
    d2 = l1 - 2.0 * d1 * c
    n1 = kn * (two_r - d1)
    n2 = kn * (two_r - d2)
    dd2 = dl1_ - 2.0 * (dd1 * c + d1 * dck)
    dn1d1 = -kn * dd1 * d1 + n1 * dd1
    tt = (dt1 * d1 + t1 * dd1) * c * s + t1 * d1 * (dck * s + c * dsk)
    g1 = 4.0 * (dn1d1 * c * c + 2.0 * n1 * d1 * c * dck) + 4.0 * tt + 2.0 * (n2 - kn * d2) * dd2
    g2 = 4.0 * (dn1d1 * s * s + 2.0 * n1 * d1 * s * dsk) - 4.0 * tt
    return g1, g2


def _update_normal(deps, state0, stress, tangent, state1, rot, weights, kn, kt, mu, two_r,
                   nsub, with_tangent, event_mode, hexagon_wise, event_tol, wofs):
    """:func:`update_kernel` for the normal projection (same arguments but ``literal``)."""
    n = deps.shape[0]
    nk = weights.shape[0]
    inv_nsub = 1.0 / nsub
    open_tol = -event_tol * two_r
    for p in numba.prange(n):  # points are independent (threads: see update_kernel_threads)
        sig = np.zeros(6)
        tan = np.zeros((6, 6))
        ec = np.zeros(6)
        for j in range(6):
            ec[j] = to_meso_sign(deps[p, j])  # sign conversion: entry
            sig[j] = 0.0
            for q in range(6):
                tan[j, q] = 0.0
        for f in range(NX):
            state1[p, f] = state0[p, f]
        for f in range(NX + NF * nk, state0.shape[1]):
            state1[p, f] = state0[p, f]  # the renewal block, if any
        for k in range(nk):
            b = NX + NF * k
            st = int(state0[p, b + ST])
            alive_a = (st & BUCKLED_A) == 0
            alive_b = (st & BUCKLED_B) == 0
            if not (alive_a or alive_b):
                for f in range(NF):
                    state1[p, b + f] = state0[p, b + f]
                continue  # buckled for good: no force, no update
            st &= ~(SLIDE_A | SLIDE_B)
            l1 = state0[p, b + L1]
            l2 = state0[p, b + L2]
            l3 = state0[p, b + L3]
            d1 = state0[p, b + D1]
            sa = state0[p, b + SA]
            ca = state0[p, b + CA]
            t1 = state0[p, b + T1]
            d3 = state0[p, b + D3]
            sb = state0[p, b + SB]
            cb = state0[p, b + CB]
            t3 = state0[p, b + T3]
            # local normal strains of one sub-step, compression positive
            e0 = 0.0
            e1 = 0.0
            e2 = 0.0
            for j in range(6):
                e0 += rot[k, 0, j] * ec[j]
                e1 += rot[k, 1, j] * ec[j]
                e2 += rot[k, 2, j] * ec[j]
            e0 *= inv_nsub
            e1 *= inv_nsub
            e2 *= inv_nsub
            # derivatives: l_i wrt E_i; hexagon A wrt (E_n, E_t), B wrt (E_n, E_w)
            l1u = 0.0
            l2v = 0.0
            l3v = 0.0
            d1u = sau = cau = t1u = 0.0
            d1v = sav = cav = t1v = 0.0
            d3u = sbu = cbu = t3u = 0.0
            d3v = sbv = cbv = t3v = 0.0
            slide_a = False
            slide_b = False
            for _ in range(nsub):
                dl1 = -e0 * l1  # normal projection, current l_i
                dl2 = -e1 * l2
                dl3 = -e2 * l3
                dl1u = -(inv_nsub * l1 + e0 * l1u)
                dl2v = -(inv_nsub * l2 + e1 * l2v)
                dl3v = -(inv_nsub * l3 + e2 * l3v)
                bad_a = False
                bad_b = False
                if alive_a:
                    d1n, sn, cn, t1n, slide_a, bad_a, rx, tx = _hex_step(
                        l1, l2, dl1, dl2, d1, sa, ca, t1, kn, kt, mu, two_r)
                    if with_tangent:  # u = E_n moves l1 only, v = E_t moves l2 only
                        d1u, sau, cau, t1u = _hex_dir(
                            slide_a, d1n, sn, cn, t1n, rx, tx, d1, sa, ca, kn, kt, two_r,
                            l1u + dl1u, 0.0, d1u, sau, cau, t1u)
                        d1v, sav, cav, t1v = _hex_dir(
                            slide_a, d1n, sn, cn, t1n, rx, tx, d1, sa, ca, kn, kt, two_r,
                            0.0, l2v + dl2v, d1v, sav, cav, t1v)
                    d1, sa, ca, t1 = d1n, sn, cn, t1n
                if alive_b:
                    d3n, sn, cn, t3n, slide_b, bad_b, rx, tx = _hex_step(
                        l1, l3, dl1, dl3, d3, sb, cb, t3, kn, kt, mu, two_r)
                    if with_tangent:  # u = E_n, v = E_w
                        d3u, sbu, cbu, t3u = _hex_dir(
                            slide_b, d3n, sn, cn, t3n, rx, tx, d3, sb, cb, kn, kt, two_r,
                            l1u + dl1u, 0.0, d3u, sbu, cbu, t3u)
                        d3v, sbv, cbv, t3v = _hex_dir(
                            slide_b, d3n, sn, cn, t3n, rx, tx, d3, sb, cb, kn, kt, two_r,
                            0.0, l3v + dl3v, d3v, sbv, cbv, t3v)
                    d3, sb, cb, t3 = d3n, sn, cn, t3n
                l1 += dl1
                l2 += dl2
                l3 += dl3
                l1u += dl1u
                l2v += dl2v
                l3v += dl3v
                st, alive_a, alive_b, gone = _opening(
                    st, alive_a, alive_b, bad_a, bad_b, l1, d1, ca, d3, cb, two_r, open_tol,
                    hexagon_wise, event_mode)
                if gone:
                    break
            if alive_a and slide_a:
                st |= SLIDE_A
            if alive_b and slide_b:
                st |= SLIDE_B
            _store(state1, p, b, l1, l2, l3, d1, sa, ca, t1, d3, sb, cb, t3, st)
            s1 = 0.0
            s2 = 0.0
            s3 = 0.0
            if alive_a:
                a1, s2 = _hex_stress(l1, d1, sa, ca, t1, kn, two_r)
                s1 += a1
            if alive_b:
                b1, s3 = _hex_stress(l1, d3, sb, cb, t3, kn, two_r)
                s1 += b1
            wk = weights[k] if wofs == 0 else state0[p, wofs + k]
            s1 *= wk
            s2 *= wk
            s3 *= wk
            for j in range(6):
                sig[j] += rot[k, 0, j] * s1 + rot[k, 1, j] * s2 + rot[k, 2, j] * s3
            if with_tangent:
                g00 = g01 = g02 = g10 = g11 = g20 = g22 = 0.0
                if alive_a:
                    a1u, a2u = _stress_dir(l1, d1, sa, ca, t1, kn, two_r, l1u, d1u, sau, cau, t1u)
                    a1v, a2v = _stress_dir(l1, d1, sa, ca, t1, kn, two_r, 0.0, d1v, sav, cav, t1v)
                    g00 += a1u
                    g01 = a1v
                    g10 = a2u
                    g11 = a2v
                if alive_b:
                    b1u, b3u = _stress_dir(l1, d3, sb, cb, t3, kn, two_r, l1u, d3u, sbu, cbu, t3u)
                    b1v, b3v = _stress_dir(l1, d3, sb, cb, t3, kn, two_r, 0.0, d3v, sbv, cbv, t3v)
                    g00 += b1u
                    g02 = b1v
                    g20 = b3u
                    g22 = b3v
                for q in range(6):
                    r0 = rot[k, 0, q] * wk
                    r1 = rot[k, 1, q] * wk
                    r2 = rot[k, 2, q] * wk
                    h0 = g00 * r0 + g01 * r1 + g02 * r2
                    h1 = g10 * r0 + g11 * r1
                    h2 = g20 * r0 + g22 * r2
                    for j in range(6):
                        tan[j, q] += rot[k, 0, j] * h0 + rot[k, 1, j] * h1 + rot[k, 2, j] * h2
        # volume: V_m = V0 J, J = exp(-eps_v), eps_v compression positive
        eps_v = state0[p, 0] + ec[0] + ec[1] + ec[2]
        state1[p, 0] = eps_v
        for j in range(6):
            state1[p, 1 + j] = state0[p, 1 + j] + deps[p, j]
        inv_vm = math.exp(eps_v) / state0[p, V0]
        for j in range(6):
            sc = sig[j] * inv_vm
            stress[p, j] = to_meso_sign(sc)  # sign conversion: exit
            if with_tangent:
                for q in range(6):
                    # d(-sc)/d(-ec) = d sc / d ec; d(1/V_m)/d ec_q = 1/V_m (q < 3)
                    tangent[p, j, q] = tan[j, q] * inv_vm + (sc if q < 3 else 0.0)


def _named(func, name: str):
    """``func`` under another name: Numba's on-disk cache is keyed by the function's
    qualified name, so the serial and the threaded compilation of one body need two names
    (with one, each would load the other's machine code from the cache)."""
    twin = types.FunctionType(func.__code__, func.__globals__, name, func.__defaults__,
                              func.__closure__)
    twin.__qualname__ = name
    twin.__doc__ = func.__doc__
    return twin


# One body, two compilations: serial (the FE: one thread per rank) and thread-parallel
# over points (material-point batches; NUMBA_NUM_THREADS threads). In the serial one
# prange is range. Every point is computed by the same code in either, so the results
# are bitwise equal.
update_kernel = numba.njit(**_JIT)(_named(_update_general, "update_kernel"))
update_kernel_normal = numba.njit(**_JIT)(_named(_update_normal, "update_kernel_normal"))
update_kernel_threads = numba.njit(parallel=True, **_JIT)(
    _named(_update_general, "update_kernel_threads"))
update_kernel_normal_threads = numba.njit(parallel=True, **_JIT)(
    _named(_update_normal, "update_kernel_normal_threads"))
