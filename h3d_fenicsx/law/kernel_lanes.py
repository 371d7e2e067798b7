"""The update of the normal projection with one sub-step, vectorised over meso-structures.

The FE's case (``localisation = "normal"``, one kernel sub-step per load step) with the
equations of :mod:`h3d_fenicsx.law.hexagon` evaluated as passes over *lanes*: the living
meso-structures of a point are taken in chunks of ``CHUNK``, their fields gathered into a
flat scratch whose rows sit at compile-time offsets (so that LLVM emits packed vector
instructions with no run-time alias checks), and every hexagon of the chunk goes through
the same fixed sequence (start, predictor, two Newton evaluations of (9c), Coulomb
check). A hexagon whose Newton has not converged after the two evaluations, or that
reaches the geometric limit, is redone by the scalar :func:`hexagon.hex_step` (the same
expressions). The sliding hexagons are packed into a second scratch and solved on the
cone (eq. A4 with C_1) the same way.

Only the living meso-structures are read and written: a buckled one costs its status
byte (:mod:`h3d_fenicsx.law.layout`), and they are listed branch-free before the chunks
are formed. The rotation rows of a chunk that is a whole block of the set (nothing
buckled in it) are read in place from a table in blocks (:func:`rotation_blocks`).

The sums (16) and the tangent's sums are *lane accumulators*: lane i of a row adds the
terms of lane i of every chunk of the point (elementwise, so that it vectorises), and
the lanes are added once per point as four partial sums in an order the source fixes
(:func:`_lane_sum`). The result differs from a sequential sum at round-off level, and
depends only on the point's own state, never on the partition, the threads or the
compilation (no fast-math flag).

Tangent. With one sub-step the start state does not depend on the increment, so the
forward derivatives of :func:`hexagon.hex_dir` start from zero: hexagon A depends on
the local normal strains (E_n, E_t) only (B on (E_n, E_w)), two directions per
hexagon, chained to the six Mandel components at the end, d sigma / d ec = R^T G R with
G[i, m] = d sigma_loc_i / d E_m.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from h3d_fenicsx.law.hexagon import BALANCE_TOL, hex_step, predictor
from h3d_fenicsx.law.kernel import (
    _JIT,
    _JIT_INLINE,
    _named,
    _sofs,
    copy_frame,
    finish_point,
    opening_rule,
    to_meso_sign,
)
from h3d_fenicsx.law.layout import (
    BUCKLED,
    BUCKLED_A,
    BUCKLED_B,
    D1,
    D3,
    L1,
    L2,
    L3,
    NFIELDS,
    NX,
    SLIDE_A,
    SLIDE_B,
    T1,
    T3,
    V0,
)

#: Meso-structures per chunk (lanes). The scratches of a chunk (about 100 KiB) stay in L2.
CHUNK = 64
_CH = 2 * CHUNK  # hexagon lanes per chunk
#: Row strides of the scratches: a few lanes more than the lanes, so that the rows of a
#: pass do not sit a power of two apart (the same cache sets, loads that wait for
#: unrelated stores at a 4 KiB distance). On the AMD EPYC of the report it made no
#: difference beyond the noise; it is the safer layout on other caches.
_RH = _CH + 8
_RM = CHUNK + 8

# Rows of the hexagon scratch (_CH lanes, stride _RH): inputs, the solve, the outputs.
(H_L1, H_L2, H_D1, H_T1, H_EN, H_EV, H_S, H_C, H_DL1, H_DL2, H_X, H_DX, H_SN, H_CN, H_TN,
 H_TXC, H_RXC, H_SLIDE, H_XI, H_BAD, H_OPEN, H_SNN, H_STT, H_GNU, H_GNV, H_GTU, H_GTV,
 H_LANE, H_XU, H_XV, H_D2U, H_D2V, H_DMIN, H_W2, H_ATT) = range(35)
_NH = 35
# Rows of the meso scratch (CHUNK lanes, stride _RM). The rotation rows of a chunk are
# apart (:func:`_rotation_rows`).
M_WA, M_WB, M_S1, M_S2, M_S3 = range(5)  # weights of the living hexagons, local stress
M_G = 5     # 7 rows: g00 g01 g02 g10 g11 g20 g22 (weighted)
# Gradual buckling: g12 g21 (the coupling through the weakest contact), the weight's
# derivative w dS/d delta_min, and d delta_min / d(E_n, E_t, E_w) of the meso-structure.
M_G12, M_G21, M_SP, M_QN, M_QT, M_QW = range(12, 18)
M_AS = 18   # 6 rows: lane accumulators of the sums (16)
M_AT = 24   # 36 rows: lane accumulators of their derivative, entry (j, q) at row 24 + 6 j + q
_NM = 60

#: Gradual buckling (volumetric mechanism ``rearrangement``): the spread rho of the
#: buckling thresholds of a meso-structure's population, as a fraction of the mean
#: overlap (a constant of the mechanism, not a parameter: 0.1-0.6 remove the avalanches
#: and leave the calibration unchanged, demos/report/volumetric.md).
GRADUAL_SPREAD = 0.3

#: No fast-math flag anywhere: a reassociated sum or a fused multiply-add is the
#: compiler's choice, which can differ between two compilations of the same source (a
#: cached kernel and one compiled in the process gave tangents 1e-17 of their norm
#: apart); the sums of :func:`_lane_sum` are in an order the source fixes.


@numba.njit(**_JIT_INLINE)
def _start_pass(hb, nh, kn, kt, mu, two_r):
    """Start angles (eq. 8), normal-projection increments and the elastic predictor."""
    for h in range(nh):
        l1 = hb[H_L1 * _RH + h]
        l2 = hb[H_L2 * _RH + h]
        d1 = hb[H_D1 * _RH + h]
        t1 = hb[H_T1 * _RH + h]
        s = 0.5 * l2 * (1.0 / d1)  # hexagon.start_angle
        c = math.sqrt(max(1.0 - s * s, 0.0))
        dl1 = -hb[H_EN * _RH + h] * l1  # dl_i = -E_i l_i (contraction shortens)
        dl2 = -hb[H_EV * _RH + h] * l2
        hb[H_S * _RH + h] = s
        hb[H_C * _RH + h] = c
        hb[H_DL1 * _RH + h] = dl1
        hb[H_DL2 * _RH + h] = dl2
        hb[H_X * _RH + h] = predictor(dl1, dl2, d1, s, c, t1, kn, kt, mu, two_r, False, 0.0)
        hb[H_BAD * _RH + h] = 0.0


@numba.njit(**_JIT_INLINE)
def _slide_predictor_pass(hb, nh, kn, kt, mu, two_r):
    """The predictor on the cone (eq. A4 with C_1) for packed sliding hexagons."""
    for h in range(nh):
        d1 = hb[H_D1 * _RH + h]
        hb[H_X * _RH + h] = predictor(hb[H_DL1 * _RH + h], hb[H_DL2 * _RH + h], d1,
                                      hb[H_S * _RH + h], hb[H_C * _RH + h], hb[H_T1 * _RH + h],
                                      kn, kt, mu, two_r, True, hb[H_XI * _RH + h])
        hb[H_BAD * _RH + h] = 0.0


@numba.njit(**_JIT_INLINE)
def _put_iterate(hb, h, sn, cn, tn, txc, rxc):
    """The values at a Newton iterate x of lane h (hexagon.balance's outputs), which
    the outputs and the tangent read: s', c', T1', c' dT1'/dx, c' dR/dx."""
    hb[H_SN * _RH + h] = sn
    hb[H_CN * _RH + h] = cn
    hb[H_TN * _RH + h] = tn
    hb[H_TXC * _RH + h] = txc
    hb[H_RXC * _RH + h] = rxc


@numba.njit(**_JIT_INLINE)
def _eval_pass(hb, nh, kn, kt, mu, two_r, slide, correct):
    """One Newton evaluation of the balance row (9c) on every lane (hexagon.balance,
    branch-free: the geometric limit s' >= 1 only sets H_BAD). With ``correct`` the
    step is applied to H_X; otherwise the end values at H_X are kept with the step."""
    tol = BALANCE_TOL * two_r
    for h in range(nh):
        x = hb[H_X * _RH + h]
        d1 = hb[H_D1 * _RH + h]
        s = hb[H_S * _RH + h]
        c = hb[H_C * _RH + h]
        l1n = hb[H_L1 * _RH + h] + hb[H_DL1 * _RH + h]
        l2n = hb[H_L2 * _RH + h] + hb[H_DL2 * _RH + h]
        ix = 1.0 / x
        sn = 0.5 * l2n * ix
        q = 1.0 - sn * sn
        bad = q <= 0.0
        q = max(q, 1e-300)
        cn = math.sqrt(q)
        if slide:
            xi = hb[H_XI * _RH + h]
            tn = xi * mu * kn * (two_r - x)
            txc = -xi * mu * kn * cn
        else:
            ktd = kt * d1
            tn = hb[H_T1 * _RH + h] + ktd * (sn * c - cn * s)
            txc = -ktd * sn * (c * cn + s * sn) * ix
        r = kn * (two_r - l1n) + kn * cn * (3.0 * x - two_r) - tn * (1.0 + sn)
        rxc = (kn * (3.0 * q + (3.0 * x - two_r) * sn * sn * ix) - txc * (1.0 + sn)
               + tn * sn * cn * ix)
        dx = -r * cn / rxc
        if bad:
            hb[H_BAD * _RH + h] = 1.0
        if correct:
            # the scalar rule (hexagon.solve_balance): a correction below the
            # tolerance is not applied, the values belong to the iterate
            hb[H_X * _RH + h] = x + dx if abs(dx) > tol else x
        else:
            hb[H_DX * _RH + h] = dx
            _put_iterate(hb, h, sn, cn, tn, txc, rxc)


@numba.njit(**_JIT_INLINE)
def _attention_pass(hb, nh, kn, mu, two_r):
    """``H_ATT``: the lanes the elastic passes cannot finish (the geometric limit,
    Newton not converged, or the Coulomb check violated on the trial), so that the
    scalar loop of :func:`_solve_lanes` skips the others at the cost of one test; returns
    their number (idle lanes included), so that a chunk with none skips the loop."""
    tol = BALANCE_TOL * two_r
    n = 0
    for h in range(nh):
        att = ((hb[H_BAD * _RH + h] != 0.0) | (not abs(hb[H_DX * _RH + h]) <= tol)
               | (abs(hb[H_TN * _RH + h]) > mu * kn * (two_r - hb[H_X * _RH + h])))
        hb[H_ATT * _RH + h] = 1.0 if att else 0.0
        hb[H_SLIDE * _RH + h] = 0.0
        n += np.int64(att)
    return n


@numba.njit(**_JIT_INLINE)
def _scalar_redo(hb, h, kn, kt, mu, two_r):
    """The scalar sub-step for one lane (Newton not converged, or the geometric limit)."""
    l1 = hb[H_L1 * _RH + h]
    l2 = hb[H_L2 * _RH + h]
    x, sn, cn, tn, slide, bad, rxc, txc = hex_step(
        l1, l2, hb[H_DL1 * _RH + h], hb[H_DL2 * _RH + h], hb[H_D1 * _RH + h],
        hb[H_S * _RH + h], hb[H_C * _RH + h], hb[H_T1 * _RH + h], kn, kt, mu, two_r)
    hb[H_X * _RH + h] = x
    _put_iterate(hb, h, sn, cn, tn, txc, rxc)
    hb[H_SLIDE * _RH + h] = 1.0 if slide else 0.0
    hb[H_BAD * _RH + h] = 1.0 if bad else 0.0


#: Rows a packed sliding hexagon carries to the second scratch and back.
_SLIDE_IN = (H_L1, H_L2, H_D1, H_T1, H_S, H_C, H_DL1, H_DL2, H_XI)
_SLIDE_OUT = (H_X, H_SN, H_CN, H_TN, H_TXC, H_RXC, H_BAD)


@numba.njit(**_JIT_INLINE)
def _solve_lanes(hb, zb, nh, alive, kn, kt, mu, two_r):
    """Every hexagon lane through hexagon.hex_step: elastic trial, Coulomb check, cone."""
    tol = BALANCE_TOL * two_r
    _start_pass(hb, nh, kn, kt, mu, two_r)
    _eval_pass(hb, nh, kn, kt, mu, two_r, False, True)
    _eval_pass(hb, nh, kn, kt, mu, two_r, False, False)
    if _attention_pass(hb, nh, kn, mu, two_r) == 0:
        return  # every lane elastic and converged: the common case before the peak
    ns = 0
    for h in range(nh):
        if hb[H_ATT * _RH + h] == 0.0 or not alive[h]:
            continue
        if hb[H_BAD * _RH + h] != 0.0 or not abs(hb[H_DX * _RH + h]) <= tol:
            _scalar_redo(hb, h, kn, kt, mu, two_r)
            continue
        tn = hb[H_TN * _RH + h]
        if abs(tn) > mu * kn * (two_r - hb[H_X * _RH + h]):  # Coulomb check on the trial
            hb[H_XI * _RH + h] = 1.0 if tn >= 0.0 else -1.0
            for r in _SLIDE_IN:
                zb[r * _RH + ns] = hb[r * _RH + h]
            zb[H_LANE * _RH + ns] = h
            ns += 1
    if ns == 0:
        return
    _slide_predictor_pass(zb, ns, kn, kt, mu, two_r)
    _eval_pass(zb, ns, kn, kt, mu, two_r, True, True)
    _eval_pass(zb, ns, kn, kt, mu, two_r, True, False)
    for z in range(ns):
        h = int(zb[H_LANE * _RH + z])
        hb[H_SLIDE * _RH + h] = 1.0
        if zb[H_BAD * _RH + z] != 0.0 or not abs(zb[H_DX * _RH + z]) <= tol:
            _scalar_redo(hb, h, kn, kt, mu, two_r)
            continue
        for r in _SLIDE_OUT:
            hb[r * _RH + h] = zb[r * _RH + z]


@numba.njit(**_JIT_INLINE)
def _outputs_pass(hb, nh, kn, two_r, open_tol):
    """Opening check (no fused multiply-adds: the overlaps are those of the scalar rule,
    to the bit) and meso-stress (17)."""
    for h in range(nh):
        l1n = hb[H_L1 * _RH + h] + hb[H_DL1 * _RH + h]
        x = hb[H_X * _RH + h]
        sn = hb[H_SN * _RH + h]
        cn = hb[H_CN * _RH + h]
        tn = hb[H_TN * _RH + h]
        d2 = l1n - 2.0 * x * cn
        n1 = kn * (two_r - x)
        n2 = kn * (two_r - d2)
        opened = (hb[H_BAD * _RH + h] != 0.0) | (two_r - x < open_tol) | (two_r - d2 < open_tol)
        hb[H_OPEN * _RH + h] = 1.0 if opened else 0.0
        a = 4.0 * x * (n1 * cn + tn * sn)  # eq. (17): 4 d1 (N1 cos + T1 sin)
        b = 4.0 * x * (n1 * sn - tn * cn)
        hb[H_SNN * _RH + h] = a * cn + 2.0 * n2 * d2
        hb[H_STT * _RH + h] = b * sn


@numba.njit(**_JIT)
def _tangent_pass(hb, nh, kn, kt, two_r, gradual):
    """The two derivatives of each hexagon's meso-stress (17): hexagon.hex_dir from a
    zero start (one sub-step), then hexagon.stress_dir; with ``gradual`` also those of
    the distances d1 and d2 (for the weight of gradual buckling)."""
    for h in range(nh):
        l1 = hb[H_L1 * _RH + h]
        l2 = hb[H_L2 * _RH + h]
        l1n = l1 + hb[H_DL1 * _RH + h]
        x = hb[H_X * _RH + h]
        sn = hb[H_SN * _RH + h]
        cn = hb[H_CN * _RH + h]
        tn = hb[H_TN * _RH + h]
        d2 = l1n - 2.0 * x * cn
        n1 = kn * (two_r - x)
        n2 = kn * (two_r - d2)
        d1 = hb[H_D1 * _RH + h]
        s = hb[H_S * _RH + h]
        c = hb[H_C * _RH + h]
        ix = 1.0 / x
        icn = 1.0 / cn
        irx = -cn / hb[H_RXC * _RH + h]  # dx = -drx / R_x
        tx = hb[H_TXC * _RH + h] * icn
        elastic = hb[H_SLIDE * _RH + h] == 0.0
        # u = E_n: dl1' = -l1, l2 fixed (hexagon.hex_dir with a zero start)
        xu = kn * l1 * irx
        su = -sn * xu * ix
        cu = -sn * su * icn
        tu = tx * xu
        # v = E_t (or E_w): dl2' = -l2
        dsx = -0.5 * l2 * ix
        dcx = -sn * dsx * icn
        dtx = kt * d1 * (c * dsx - s * dcx) if elastic else 0.0
        xv = (kn * (3.0 * x - two_r) * dcx - dtx * (1.0 + sn) - tn * dsx) * irx
        sv = dsx - sn * xv * ix
        cv = -sn * sv * icn
        tv = dtx + tx * xv
        # hexagon.stress_dir along u (dl1 = -l1) and v (dl1 = 0)
        dd2u = -l1 - 2.0 * (xu * cn + x * cu)
        dd2v = -2.0 * (xv * cn + x * cv)
        n1x = n1 * x
        f1 = kn * x - n1  # d(n1 x)/dx = -(kn x - n1)
        ttu = (tu * x + tn * xu) * cn * sn + tn * x * (cu * sn + cn * su)
        ttv = (tv * x + tn * xv) * cn * sn + tn * x * (cv * sn + cn * sv)
        m2 = 2.0 * (n2 - kn * d2)
        hb[H_GNU * _RH + h] = (4.0 * (-f1 * xu * cn * cn + 2.0 * n1x * cn * cu) + 4.0 * ttu
                               + m2 * dd2u)
        hb[H_GNV * _RH + h] = (4.0 * (-f1 * xv * cn * cn + 2.0 * n1x * cn * cv) + 4.0 * ttv
                               + m2 * dd2v)
        hb[H_GTU * _RH + h] = 4.0 * (-f1 * xu * sn * sn + 2.0 * n1x * sn * su) - 4.0 * ttu
        hb[H_GTV * _RH + h] = 4.0 * (-f1 * xv * sn * sn + 2.0 * n1x * sn * sv) - 4.0 * ttv
        if gradual:
            hb[H_XU * _RH + h] = xu
            hb[H_XV * _RH + h] = xv
            hb[H_D2U * _RH + h] = dd2u
            hb[H_D2V * _RH + h] = dd2v


@numba.njit(**_JIT_INLINE)
def _accumulate(mb, rb, with_tangent):
    """Add the chunk's terms of the average (16), and of its derivative, to the lane
    accumulators ``M_AS`` (6 rows) and ``M_AT`` (36 rows, entry (j, q) at 6 j + q): lane
    i of a row sums the terms of the lanes i of every chunk of the point. Elementwise
    over the lanes (no reduction inside a chunk), so that it vectorises without a
    reassociation asked of the compiler; the lanes are added once per point, in an
    order the source fixes (:func:`_lane_sum`). Idle lanes carry zero terms."""
    for j in range(6):
        for i in range(CHUNK):
            mb[(M_AS + j) * _RM + i] += (rb[j * CHUNK + i] * mb[M_S1 * _RM + i]
                                           + rb[(6 + j) * CHUNK + i] * mb[M_S2 * _RM + i]
                                           + rb[(12 + j) * CHUNK + i]
                                           * mb[M_S3 * _RM + i])
    if not with_tangent:
        return
    # d sigma / d ec = R^T G R: per lane H[., q] = G R[., q], then R[., j] . H[., q]
    # (g12, g21 are zero unless buckling is gradual). Three columns q at a time: the
    # rows R[., j] are loaded once for the three (the pass is bound by its loads).
    for q in range(0, 6, 3):
        for i in range(CHUNK):
            g00 = mb[M_G * _RM + i]
            g01 = mb[(M_G + 1) * _RM + i]
            g02 = mb[(M_G + 2) * _RM + i]
            g10 = mb[(M_G + 3) * _RM + i]
            g11 = mb[(M_G + 4) * _RM + i]
            g12 = mb[M_G12 * _RM + i]
            g20 = mb[(M_G + 5) * _RM + i]
            g21 = mb[M_G21 * _RM + i]
            g22 = mb[(M_G + 6) * _RM + i]
            h0, h1, h2 = _g_times(g00, g01, g02, g10, g11, g12, g20, g21, g22, rb, q, i)
            k0, k1, k2 = _g_times(g00, g01, g02, g10, g11, g12, g20, g21, g22, rb, q + 1, i)
            m0, m1, m2 = _g_times(g00, g01, g02, g10, g11, g12, g20, g21, g22, rb, q + 2, i)
            for j in range(6):
                a0 = rb[j * CHUNK + i]
                a1 = rb[(6 + j) * CHUNK + i]
                a2 = rb[(12 + j) * CHUNK + i]
                o = (M_AT + 6 * j + q) * _RM + i
                mb[o] += a0 * h0 + a1 * h1 + a2 * h2
                mb[o + _RM] += a0 * k0 + a1 * k1 + a2 * k2
                mb[o + 2 * _RM] += a0 * m0 + a1 * m1 + a2 * m2


@numba.njit(**_JIT_INLINE)
def _g_times(g00, g01, g02, g10, g11, g12, g20, g21, g22, rb, q, i):
    """Column q of G R for lane i (the products in the order of the tangent's sums)."""
    r0 = rb[q * CHUNK + i]
    r1 = rb[(6 + q) * CHUNK + i]
    r2 = rb[(12 + q) * CHUNK + i]
    return (g00 * r0 + g01 * r1 + g02 * r2, g10 * r0 + g11 * r1 + g12 * r2,
            g20 * r0 + g22 * r2 + g21 * r1)


@numba.njit(**_JIT_INLINE)
def _clear_idle(mb, m):
    """Zero the terms of a short chunk's idle lanes [m, CHUNK) (their hexagon rows hold
    another chunk's values, or none)."""
    for r in (M_S1, M_S2, M_S3, M_G, M_G + 1, M_G + 2, M_G + 3, M_G + 4, M_G + 5, M_G + 6,
              M_G12, M_G21):
        for i in range(m, CHUNK):
            mb[r * _RM + i] = 0.0


@numba.njit(**_JIT_INLINE)
def _lane_sum(mb, row):
    """The sum of a lane accumulator: four partial sums of the lanes i = 0, 1, 2, 3
    (mod 4) added pairwise, an order fixed by the source (no fast-math flag: the
    compiler may pack it into one vector, never reorder it)."""
    o = row * _RM
    s0 = 0.0
    s1 = 0.0
    s2 = 0.0
    s3 = 0.0
    for i in range(0, CHUNK, 4):
        s0 += mb[o + i]
        s1 += mb[o + i + 1]
        s2 += mb[o + i + 2]
        s3 += mb[o + i + 3]
    return (s0 + s1) + (s2 + s3)


@numba.njit(**_JIT_INLINE)
def _point_sums(mb, sig, tan, with_tangent):
    """The point's sums (16) and their derivative from the lane accumulators, which
    are then cleared for the next point."""
    for j in range(6):
        sig[j] = _lane_sum(mb, M_AS + j)
    if with_tangent:
        for j in range(6):
            for q in range(6):
                tan[j, q] = _lane_sum(mb, M_AT + 6 * j + q)
    for i in range(M_AS * _RM, _NM * _RM):
        mb[i] = 0.0


@numba.njit(**_JIT_INLINE)
def _weighted_pass(hb, mb, m, with_tangent, gradual):
    """The chunk's local meso-stress and its derivatives G, weighted by the weights of
    the living hexagons (``M_WA``, ``M_WB``: 0 for a buckled one); with ``gradual`` the
    derivative of the weights too (:func:`_gradual_pass`)."""
    for i in range(m):
        b = CHUNK + i
        wa = mb[M_WA * _RM + i]
        wb = mb[M_WB * _RM + i]
        mb[M_S1 * _RM + i] = wa * hb[H_SNN * _RH + i] + wb * hb[H_SNN * _RH + b]
        mb[M_S2 * _RM + i] = wa * hb[H_STT * _RH + i]
        mb[M_S3 * _RM + i] = wb * hb[H_STT * _RH + b]
    if with_tangent:
        for i in range(m):
            b = CHUNK + i
            wa = mb[M_WA * _RM + i]
            wb = mb[M_WB * _RM + i]
            mb[M_G * _RM + i] = wa * hb[H_GNU * _RH + i] + wb * hb[H_GNU * _RH + b]
            mb[(M_G + 1) * _RM + i] = wa * hb[H_GNV * _RH + i]
            mb[(M_G + 2) * _RM + i] = wb * hb[H_GNV * _RH + b]
            mb[(M_G + 3) * _RM + i] = wa * hb[H_GTU * _RH + i]
            mb[(M_G + 4) * _RM + i] = wa * hb[H_GTV * _RH + i]
            mb[(M_G + 5) * _RM + i] = wb * hb[H_GTU * _RH + b]
            mb[(M_G + 6) * _RM + i] = wb * hb[H_GTV * _RH + b]
    if with_tangent and gradual:
        for i in range(m):
            b = CHUNK + i
            sp = mb[M_SP * _RM + i]
            ta = hb[H_STT * _RH + i] if mb[M_WA * _RM + i] > 0.0 else 0.0
            tb = hb[H_STT * _RH + b] if mb[M_WB * _RM + i] > 0.0 else 0.0
            sn = ((hb[H_SNN * _RH + i] if mb[M_WA * _RM + i] > 0.0 else 0.0)
                  + (hb[H_SNN * _RH + b] if mb[M_WB * _RM + i] > 0.0 else 0.0))
            qn = sp * mb[M_QN * _RM + i]
            qt = sp * mb[M_QT * _RM + i]
            qw = sp * mb[M_QW * _RM + i]
            mb[M_G * _RM + i] += sn * qn
            mb[(M_G + 1) * _RM + i] += sn * qt
            mb[(M_G + 2) * _RM + i] += sn * qw
            mb[(M_G + 3) * _RM + i] += ta * qn
            mb[(M_G + 4) * _RM + i] += ta * qt
            mb[M_G12 * _RM + i] = ta * qw
            mb[(M_G + 5) * _RM + i] += tb * qn
            mb[M_G21 * _RM + i] = tb * qt
            mb[(M_G + 6) * _RM + i] += tb * qw


@numba.njit(**_JIT_INLINE)
def _gradual_pass(hb, mb, m, two_r, scale, with_tangent):
    """Gradual buckling: each meso-structure's weight times S(x), x = delta_min / scale,
    S = 3 x^2 - 2 x^3 on [0, 1] (0 below, 1 above), delta_min the smallest overlap of
    its four contacts (eqs. 8, A2) and ``scale`` = rho times the mean overlap at the
    last renewal (frozen over the step, so that the stress is a smooth function of the
    increment). With the tangent: ``M_SP`` = w dS/d delta_min and ``M_QN..M_QW`` =
    d delta_min / d(E_n, E_t, E_w) (compression +). A meso-structure with an opening
    (or a hexagon at the geometric limit) weighs 0. Branch-free passes (selects), so
    that they vectorise like the others."""
    inv = 1.0 / scale
    for h in range(CHUNK + m):  # per hexagon: its weaker contact (ties: contact 1)
        x = hb[H_X * _RH + h]
        o1 = two_r - x
        # contact 2 (4), eq. (8) along n, formed as _outputs_pass forms it
        o2 = two_r - ((hb[H_L1 * _RH + h] + hb[H_DL1 * _RH + h]) - 2.0 * x * hb[H_CN * _RH + h])
        hb[H_DMIN * _RH + h] = min(o1, o2)
        hb[H_W2 * _RH + h] = 1.0 if o2 < o1 else 0.0
    for i in range(m):
        b = CHUNK + i
        wa = mb[M_WA * _RM + i]
        wb = mb[M_WB * _RM + i]
        da = hb[H_DMIN * _RH + i] if wa > 0.0 else math.inf
        db = hb[H_DMIN * _RH + b] if wb > 0.0 else math.inf
        bad = ((wa > 0.0) & (hb[H_OPEN * _RH + i] != 0.0)) | (
            (wb > 0.0) & (hb[H_OPEN * _RH + b] != 0.0))
        xc = min(max(min(da, db) * inv, 0.0), 1.0)
        sx = 0.0 if bad else xc * xc * (3.0 - 2.0 * xc)
        mb[M_WA * _RM + i] = wa * sx
        mb[M_WB * _RM + i] = wb * sx
        if with_tangent:  # 6 x (1 - x) vanishes outside (0, 1)
            mb[M_SP * _RM + i] = 0.0 if bad else max(wa, wb) * 6.0 * xc * (1.0 - xc) * inv
            two_a = hb[H_W2 * _RH + i] != 0.0
            two_b = hb[H_W2 * _RH + b] != 0.0
            ua = -(hb[H_D2U * _RH + i] if two_a else hb[H_XU * _RH + i])
            va = -(hb[H_D2V * _RH + i] if two_a else hb[H_XV * _RH + i])
            ub = -(hb[H_D2U * _RH + b] if two_b else hb[H_XU * _RH + b])
            vb = -(hb[H_D2V * _RH + b] if two_b else hb[H_XV * _RH + b])
            in_b = db < da  # (ties: hexagon A)
            mb[M_QN * _RM + i] = ub if in_b else ua
            mb[M_QT * _RM + i] = 0.0 if in_b else va
            mb[M_QW * _RM + i] = vb if in_b else 0.0

@numba.njit(**_JIT_INLINE)
def _gather(state0, sb0, p, so, k, i, hb, alive):
    """Meso-structure k of point p into lane i of the chunk (hexagon B at lane CHUNK + i)."""
    b0 = NX + NFIELDS * k
    st = sb0[p, so + k]
    b = CHUNK + i
    alive[i] = (st & BUCKLED_A) == 0
    alive[b] = (st & BUCKLED_B) == 0
    l1 = state0[p, b0 + L1]
    hb[H_L1 * _RH + i] = l1
    hb[H_L2 * _RH + i] = state0[p, b0 + L2]
    hb[H_D1 * _RH + i] = state0[p, b0 + D1]
    hb[H_T1 * _RH + i] = state0[p, b0 + T1]
    hb[H_L1 * _RH + b] = l1
    hb[H_L2 * _RH + b] = state0[p, b0 + L3]
    hb[H_D1 * _RH + b] = state0[p, b0 + D3]
    hb[H_T1 * _RH + b] = state0[p, b0 + T3]


@numba.njit(**_JIT_INLINE)
def _rotation_rows(rot3, rotk, live, c0, m, rs):
    """The rotation rows of the chunk ``live[c0:c0 + m]``, ``[18 CHUNK]`` (row 6 a + j:
    R[a, j] of each lane). A chunk that is a whole block of the table ``rot3`` (no
    buckled meso-structure in it: the common case before the peak) reads the table in
    place; otherwise the rows are gathered into the scratch ``rs`` from ``rotk[K, 18]``,
    where the 18 values of a meso-structure are adjacent (a sheared state's living
    meso-structures are scattered over the set: one or two cache lines each instead
    of 18)."""
    k0 = live[c0]
    if k0 % CHUNK == 0 and live[c0 + m - 1] - k0 == m - 1:
        return rot3[k0 // CHUNK]
    for i in range(m):
        k = live[c0 + i]
        for r in range(18):
            rs[r * CHUNK + i] = rotk[k, r]
    return rs


def rotation_blocks(rot):
    """The vectorised kernel's table of rotations: the first three rows of each Mandel
    rotation ``rot[K, 6, 6]`` (n n, t t, w w) in blocks of CHUNK meso-structures,
    ``[ceil(K / CHUNK), 18 CHUNK]``: row 6 a + j of block b holds R_k[a, j] of the
    meso-structures k = b CHUNK + i (zero past K)."""
    k = rot.shape[0]
    nb = -(-k // CHUNK)
    r3 = np.zeros((nb * CHUNK, 18))
    r3[:k] = rot[:, :3, :].reshape(k, 18)
    blocks = r3.reshape(nb, CHUNK, 18).transpose(0, 2, 1).reshape(nb, 18 * CHUNK)
    return np.ascontiguousarray(blocks)


@numba.njit(**_JIT_INLINE)
def _living(sb, p, so, nk, out):
    """The living (not wholly buckled) meso-structures of point p, in order, into
    ``out``; returns their number. Branch-free (a store and a conditional count per
    meso-structure): in a sheared state most are buckled, in no predictable pattern."""
    nl = 0
    for k in range(nk):
        out[nl] = k
        nl += np.int64((sb[p, so + k] & BUCKLED) != BUCKLED)
    return nl


@numba.njit(**_JIT_INLINE)
def _form_chunk(state, sb, p, so, live, c0, m, idx, hb, alive, rot3, rotk, rs):
    """The chunk of the living meso-structures ``live[c0:c0 + m]`` of point p: their
    indices into ``idx``, their records into the lanes (a short last chunk's idle lanes
    not alive); returns its rotation rows (:func:`_rotation_rows`)."""
    for i in range(m):
        k = live[c0 + i]
        idx[i] = k
        _gather(state, sb, p, so, k, i, hb, alive)
    for i in range(m, CHUNK):
        alive[i] = False
    return _rotation_rows(rot3, rotk, live, c0, m, rs)


@numba.njit(**_JIT_INLINE)
def _strain_pass(hb, rb, m, ec):
    """Local normal strains of the chunk's lanes, E_a = R[a, :] ec (compression +):
    E_n for both hexagons, E_t for A, E_w for B."""
    e0 = ec[0]
    e1 = ec[1]
    e2 = ec[2]
    e3 = ec[3]
    e4 = ec[4]
    e5 = ec[5]
    for i in range(m):
        en = (rb[i] * e0 + rb[1 * CHUNK + i] * e1
              + rb[2 * CHUNK + i] * e2 + rb[3 * CHUNK + i] * e3
              + rb[4 * CHUNK + i] * e4 + rb[5 * CHUNK + i] * e5)
        et = (rb[6 * CHUNK + i] * e0 + rb[7 * CHUNK + i] * e1
              + rb[8 * CHUNK + i] * e2 + rb[9 * CHUNK + i] * e3
              + rb[10 * CHUNK + i] * e4 + rb[11 * CHUNK + i] * e5)
        ew = (rb[12 * CHUNK + i] * e0 + rb[13 * CHUNK + i] * e1
              + rb[14 * CHUNK + i] * e2 + rb[15 * CHUNK + i] * e3
              + rb[16 * CHUNK + i] * e4 + rb[17 * CHUNK + i] * e5)
        hb[H_EN * _RH + i] = en
        hb[H_EN * _RH + CHUNK + i] = en
        hb[H_EV * _RH + i] = et
        hb[H_EV * _RH + CHUNK + i] = ew


@numba.njit(**_JIT_INLINE)
def _finish_chunk(state0, state1, sb0, sb1, p, so, idx, m, hb, mb, alive, weights, wofs,
                  event_mode, hexagon_wise):
    """Per meso-structure of the chunk: the opening rule, the status, the end state."""
    for i in range(m):
        k = idx[i]
        b = CHUNK + i
        st = np.int64(sb0[p, so + k]) & ~(SLIDE_A | SLIDE_B)
        alive_a = alive[i]
        alive_b = alive[b]
        st, alive_a, alive_b = opening_rule(
            st, alive_a, alive_b, alive_a and hb[H_OPEN * _RH + i] != 0.0,
            alive_b and hb[H_OPEN * _RH + b] != 0.0, hexagon_wise, event_mode)
        if alive_a and hb[H_SLIDE * _RH + i] != 0.0:
            st |= SLIDE_A
        if alive_b and hb[H_SLIDE * _RH + b] != 0.0:
            st |= SLIDE_B
        sb1[p, so + k] = np.uint8(st)
        b1 = NX + NFIELDS * k
        state1[p, b1 + L1] = hb[H_L1 * _RH + i] + hb[H_DL1 * _RH + i]
        state1[p, b1 + L2] = hb[H_L2 * _RH + i] + hb[H_DL2 * _RH + i]
        state1[p, b1 + L3] = hb[H_L2 * _RH + b] + hb[H_DL2 * _RH + b]
        # a hexagon buckled before the step keeps its contact values
        if alive[i]:
            state1[p, b1 + D1] = hb[H_X * _RH + i]
            state1[p, b1 + T1] = hb[H_TN * _RH + i]
        else:
            state1[p, b1 + D1] = hb[H_D1 * _RH + i]
            state1[p, b1 + T1] = hb[H_T1 * _RH + i]
        if alive[b]:
            state1[p, b1 + D3] = hb[H_X * _RH + b]
            state1[p, b1 + T3] = hb[H_TN * _RH + b]
        else:
            state1[p, b1 + D3] = hb[H_D1 * _RH + b]
            state1[p, b1 + T3] = hb[H_T1 * _RH + b]
        wk = weights[k] if wofs == 0 else state0[p, wofs + k]
        mb[M_WA * _RM + i] = wk if alive_a else 0.0
        mb[M_WB * _RM + i] = wk if alive_b else 0.0


def _update_lanes(deps, state0, stress, tangent, state1, rot3, rotk, weights, kn, kt, mu, two_r,
                  with_tangent, event_mode, hexagon_wise, event_tol, wofs, oofs):
    """One step of every point, normal projection, one sub-step.

    Arguments as :func:`h3d_fenicsx.law.kernel.update_kernel`, but the rotations as
    ``rot3`` (the table of :func:`rotation_blocks`) and ``rotk[K, 18]`` (the first
    three rows of each, ``rotk[k, 6 a + j] = R_k[a, j]``), and no
    ``nsub``/``literal``; ``oofs``: 0, or the offset of the mean overlap at the last
    renewal (volumetric mechanism: gradual buckling, :func:`_gradual_pass`).
    """
    n = deps.shape[0]
    nk = weights.shape[0]
    open_tol = -event_tol * two_r
    sb0 = state0.view(np.uint8)
    sb1 = state1.view(np.uint8)
    so = _sofs(nk)
    for p in numba.prange(n):
        hb = np.zeros(_NH * _RH)
        zb = np.zeros(_NH * _RH)
        mb = np.zeros(_NM * _RM)
        idx = np.zeros(CHUNK, dtype=np.int64)
        live = np.empty(nk, dtype=np.int64)
        rs = np.zeros(18 * CHUNK)
        alive = np.zeros(_CH, dtype=np.bool_)
        ec = np.zeros(6)
        sig = np.zeros(6)
        tan = np.zeros((6, 6))
        for j in range(6):
            ec[j] = to_meso_sign(deps[p, j])  # sign conversion: entry
        copy_frame(state0, state1, p, nk)
        scale = GRADUAL_SPREAD * state0[p, oofs] if oofs > 0 else 0.0
        gradual = scale > 0.0  # (0 before the first renewal: removed at once)
        # a chunk is CHUNK living meso-structures (the buckled ones cost their byte)
        nl = _living(sb0, p, so, nk, live)
        for c0 in range(0, nl, CHUNK):
            m = min(CHUNK, nl - c0)
            rb = _form_chunk(state0, sb0, p, so, live, c0, m, idx, hb, alive, rot3, rotk, rs)
            _strain_pass(hb, rb, m, ec)
            # lanes [0, m) hexagons A, [CHUNK, CHUNK + m) hexagons B
            _solve_lanes(hb, zb, CHUNK + m, alive, kn, kt, mu, two_r)
            _outputs_pass(hb, CHUNK + m, kn, two_r, open_tol)
            if with_tangent:
                _tangent_pass(hb, CHUNK + m, kn, kt, two_r, gradual)
            _finish_chunk(state0, state1, sb0, sb1, p, so, idx, m, hb, mb, alive, weights,
                          wofs, event_mode, hexagon_wise)
            if gradual:
                _gradual_pass(hb, mb, m, two_r, scale, with_tangent)
            _weighted_pass(hb, mb, m, with_tangent, gradual)
            if m < CHUNK:
                _clear_idle(mb, m)
            _accumulate(mb, rb, with_tangent)
        _point_sums(mb, sig, tan, with_tangent)
        finish_point(deps, state0, state1, stress, tangent, p, ec, sig, tan, with_tangent)


update_kernel_lanes = numba.njit(**_JIT)(_named(_update_lanes, "update_kernel_lanes"))
update_kernel_lanes_threads = numba.njit(parallel=True, **_JIT)(
    _named(_update_lanes, "update_kernel_lanes_threads"))


@numba.njit(**_JIT)
def stress_kernel_lanes(state, rot3, rotk, weights, kn, two_r, stress, wofs, oofs):
    """Stress (Mandel, tension positive) carried by ``state``, eqs. (17), (16), summed
    as :func:`update_kernel_lanes` sums it: the stress of a step's end state is the
    stress that step returned, to the bit (the angles from eq. 8 as the step formed
    them, the same chunks, the same partial sums)."""
    n = state.shape[0]
    nk = weights.shape[0]
    sb = state.view(np.uint8)
    so = _sofs(nk)
    hb = np.zeros(_NH * _RH)
    mb = np.zeros(_NM * _RM)
    idx = np.zeros(CHUNK, dtype=np.int64)
    live = np.empty(nk, dtype=np.int64)
    rs = np.zeros(18 * CHUNK)
    alive = np.zeros(_CH, dtype=np.bool_)
    tan = np.zeros((6, 6))
    for p in range(n):
        sig = np.zeros(6)
        scale = GRADUAL_SPREAD * state[p, oofs] if oofs > 0 else 0.0
        nl = _living(sb, p, so, nk, live)
        for c0 in range(0, nl, CHUNK):
            m = min(CHUNK, nl - c0)
            rb = _form_chunk(state, sb, p, so, live, c0, m, idx, hb, alive, rot3, rotk, rs)
            for h in range(CHUNK + m):
                x = hb[H_D1 * _RH + h]
                sn = 0.5 * hb[H_L2 * _RH + h] * (1.0 / x)  # as _eval_pass forms it
                hb[H_X * _RH + h] = x
                hb[H_SN * _RH + h] = sn
                hb[H_CN * _RH + h] = math.sqrt(max(1.0 - sn * sn, 1e-300))
                hb[H_TN * _RH + h] = hb[H_T1 * _RH + h]
                hb[H_DL1 * _RH + h] = 0.0
                hb[H_BAD * _RH + h] = 0.0
            _outputs_pass(hb, CHUNK + m, kn, two_r, 0.0)
            for i in range(m):
                k = idx[i]
                wk = weights[k] if wofs == 0 else state[p, wofs + k]
                mb[M_WA * _RM + i] = wk if alive[i] else 0.0
                mb[M_WB * _RM + i] = wk if alive[CHUNK + i] else 0.0
            if scale > 0.0:
                _gradual_pass(hb, mb, m, two_r, scale, False)
            _weighted_pass(hb, mb, m, False, False)
            if m < CHUNK:
                _clear_idle(mb, m)
            _accumulate(mb, rb, False)
        _point_sums(mb, sig, tan, False)
        inv_vm = math.exp(state[p, 0]) / state[p, V0]
        for j in range(6):
            stress[p, j] = to_meso_sign(sig[j] * inv_vm)
