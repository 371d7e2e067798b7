"""Numba kernels of the 3D-H law: batched update of quadrature points x meso-structures.

Imports only numpy, numba and math (no DOLFINx), so it runs on any Python with numba.
Equation numbers are those of Xiong, Nicot & Yin (2017); corrections and conventions
follow H3D-NOTES (§2: G2 = T1, the 3x3 system (11) solved each increment with the
contact law applied directly; §4: signs, localisation, volume, buckling). The state
layout is :mod:`h3d_fenicsx.law.layout`, the hexagon's sub-step
:mod:`h3d_fenicsx.law.hexagon`.

This module holds the scalar update (:func:`update_kernel`: both localisations, any
number of sub-steps, buckling inside the step or flagged), the stress, statistics,
commit and pending-event kernels. The fast update of the normal projection with one
sub-step, the FE's case, is :mod:`h3d_fenicsx.law.kernel_lanes` (same equations,
vectorised over meso-structures).

Signs. The FE side is tension positive; the meso level is compression positive
(positive normal forces push grains apart, contracting strain shortens branches). The
conversion happens in ONE function, :func:`to_meso_sign`, applied to the strain
increment at the kernel entry and to the averaged stress at the exit. Everything in
between is compression positive. The tangent is the derivative of the
compression-positive stress with respect to the compression-positive increment, which
equals the FE tangent because the two sign changes cancel.

Tangent (``with_tangent``): forward-mode differentiation. Every state variable carries
its 6 derivatives with respect to the step's compression-positive Mandel increment,
propagated through each sub-step along the branch taken (elastic or plastic, xi
fixed) by the implicit function theorem on (9c) (:func:`hexagon.hex_dir`), including
the dependence of dl_i on the current l_i, then through the meso-stress (17), the
average (16) and the volume V_m = V0 J (V0 = V_d12(alpha0) of the point), J = exp(-eps_v):
d(1/V_m)/d ec_q = 1/V_m for q < 3. It is the exact derivative of the returned stress
within a regime (fixed sliding and buckling pattern).

Compilation: ``cache=True`` writes the compiled kernels next to this file; under MPI,
where several ranks may compile at once, set ``NUMBA_CACHE_DIR`` (e.g. per rank or
prewarmed) to avoid races.
"""

from __future__ import annotations

import math
import types

import numba
import numpy as np

from h3d_fenicsx.law.hexagon import hex_dir, hex_step, hex_stress, start_angle
from h3d_fenicsx.law.layout import (
    BUCKLED,
    BUCKLED_A,
    BUCKLED_B,
    D1,
    D3,
    FLAG_A,
    FLAG_B,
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

_SQRT1_2 = 1.0 / math.sqrt(2.0)
_JIT = dict(cache=True, nogil=True, fastmath=False, error_model="numpy")
_JIT_INLINE = dict(_JIT, inline="always")


@numba.njit(**_JIT)
def to_meso_sign(x):
    """The one sign conversion: FE side (tension +) <-> meso level (compression +)."""
    return -x


@numba.njit(**_JIT_INLINE)
def _sofs(nk):
    """Byte offset of the status bytes within a point's row (layout module)."""
    return 8 * (NX + NFIELDS * nk)


@numba.njit(**_JIT_INLINE)
def copy_frame(state0, state1, p, nk):
    """Copy what every update keeps of a point: the header, the status bytes and the
    renewal block (the fields of the living meso-structures are written by the update)."""
    for f in range(NX):
        state1[p, f] = state0[p, f]
    for f in range(NX + NFIELDS * nk, state0.shape[1]):
        state1[p, f] = state0[p, f]


@numba.njit(**_JIT_INLINE)
def opening_rule(st, alive_a, alive_b, open_a, open_b, hexagon_wise, event_mode):
    """What an opening does (H3D-NOTES §4), given which living hexagons opened.

    ``meso`` buckling takes both hexagons with either; in event mode the opening ones
    are only flagged (the buckled set stays frozen); otherwise they buckle now. Returns
    ``(st, alive_a, alive_b)``.
    """
    if not (open_a or open_b):
        return st, alive_a, alive_b
    if not hexagon_wise:
        open_a = alive_a
        open_b = alive_b
    if event_mode:
        if open_a:
            st |= FLAG_A
        if open_b:
            st |= FLAG_B
        return st, alive_a, alive_b
    if open_a:
        st |= BUCKLED_A
        alive_a = False
    if open_b:
        st |= BUCKLED_B
        alive_b = False
    return st, alive_a, alive_b


@numba.njit(**_JIT_INLINE)
def opening(st, alive_a, alive_b, bad_a, bad_b, l1, d1, ca, d3, cb, two_r, open_tol,
            hexagon_wise, event_mode):
    """Opening check after a sub-step (a normal force would become <= 0, beyond the band).

    Returns ``(st, alive_a, alive_b, gone)``; ``gone`` tells that the whole
    meso-structure has buckled (stop integrating it). The rule: :func:`opening_rule`.
    """
    open_a = alive_a and (bad_a or two_r - d1 < open_tol
                          or two_r - (l1 - 2.0 * d1 * ca) < open_tol)
    open_b = alive_b and (bad_b or two_r - d3 < open_tol
                          or two_r - (l1 - 2.0 * d3 * cb) < open_tol)
    st, alive_a, alive_b = opening_rule(st, alive_a, alive_b, open_a, open_b, hexagon_wise,
                                        event_mode)
    return st, alive_a, alive_b, not (alive_a or alive_b)


#: Rows of the derivative scratch ``w`` of the general kernel (six directions each).
_WL1, _WL2, _WL3 = 0, 1, 2
_WA, _WB = 3, 7          # hexagon A: d1, s, c, T1 at 3-6; B at 7-10
_WDL1, _WDL2, _WDL3 = 11, 12, 13


@numba.njit(**_JIT)
def _hex_step_rows(l1, l2, dl1, dl2, d1, s, c, t1, kn, kt, mu, two_r, with_tangent, w, rl2,
                   rdl2, rh):
    """:func:`hexagon.hex_step`, and (``with_tangent``) the derivative rows of ``w``.

    ``w`` rows: ``_WL1`` l1, ``rl2`` l2, ``_WDL1`` dl1, ``rdl2`` dl2 (read), and
    ``rh .. rh + 3`` the hexagon's d1, s, c, T1 (overwritten), six directions each.
    """
    x, sn, cn, tn, slide, bad, rxc, txc = hex_step(l1, l2, dl1, dl2, d1, s, c, t1, kn, kt, mu,
                                                   two_r)
    if with_tangent:
        for k in range(6):
            w[rh, k], w[rh + 1, k], w[rh + 2, k], w[rh + 3, k] = hex_dir(
                slide, x, sn, cn, tn, rxc, txc, d1, s, c, kn, kt, two_r,
                w[_WL1, k] + w[_WDL1, k], w[rl2, k] + w[rdl2, k], w[rh, k], w[rh + 1, k],
                w[rh + 2, k], w[rh + 3, k])
    return x, sn, cn, tn, slide, bad


@numba.njit(**_JIT)
def _hex_stress_d(l1, d1, s, c, t1, kn, w, rh, two_r, ds1, ds2):
    """Derivatives of :func:`hexagon.hex_stress` into ``ds1[6]`` (accumulated) and
    ``ds2[6]``; the hexagon's derivative rows start at ``rh`` of ``w``."""
    d2 = l1 - 2.0 * d1 * c
    n1 = kn * (two_r - d1)
    n2 = kn * (two_r - d2)
    for k in range(6):
        dd1 = w[rh, k]
        dsk = w[rh + 1, k]
        dck = w[rh + 2, k]
        dt1 = w[rh + 3, k]
        dd2 = w[_WL1, k] - 2.0 * (dd1 * c + d1 * dck)
        dn1 = -kn * dd1
        # sigma_nn = 4 n1 d1 c^2 + 4 t1 d1 c s + 2 n2 d2
        ds1[k] += (4.0 * ((dn1 * d1 + n1 * dd1) * c * c + 2.0 * n1 * d1 * c * dck)
                   + 4.0 * ((dt1 * d1 + t1 * dd1) * c * s + t1 * d1 * (dck * s + c * dsk))
                   + 2.0 * (-kn * dd2 * d2 + n2 * dd2))
        # sigma_tt = 4 n1 d1 s^2 - 4 t1 d1 c s
        ds2[k] = (4.0 * ((dn1 * d1 + n1 * dd1) * s * s + 2.0 * n1 * d1 * s * dsk)
                  - 4.0 * ((dt1 * d1 + t1 * dd1) * c * s + t1 * d1 * (dck * s + c * dsk)))


def _update_general(deps, state0, stress, tangent, state1, rot, weights, kn, kt, mu, two_r,
                    nsub, with_tangent, event_mode, literal, hexagon_wise, event_tol, wofs):
    """Integrate one step for every point (scalar, any localisation and sub-steps).

    Args:
        deps: ``[n, 6]`` step strain increments (Mandel, tension positive).
        state0, state1: ``[n, m]`` start (read only) and end state (layout module).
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
            offset of the per-point weights in the state (the renewal block).
    """
    n = deps.shape[0]
    nk = weights.shape[0]
    inv_nsub = 1.0 / nsub
    open_tol = -event_tol * two_r
    sb0 = state0.view(np.uint8)
    sb1 = state1.view(np.uint8)
    so = _sofs(nk)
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
        copy_frame(state0, state1, p, nk)
        for k in range(nk):
            st = np.int64(sb0[p, so + k])
            alive_a = (st & BUCKLED_A) == 0
            alive_b = (st & BUCKLED_B) == 0
            if not (alive_a or alive_b):
                continue  # buckled for good: no force, no update
            st &= ~(SLIDE_A | SLIDE_B)
            l1 = state0[p, NX + NFIELDS * k + L1]
            l2 = state0[p, NX + NFIELDS * k + L2]
            l3 = state0[p, NX + NFIELDS * k + L3]
            d1 = state0[p, NX + NFIELDS * k + D1]
            t1 = state0[p, NX + NFIELDS * k + T1]
            d3 = state0[p, NX + NFIELDS * k + D3]
            t3 = state0[p, NX + NFIELDS * k + T3]
            sa, ca = start_angle(l2, d1)
            sb, cb = start_angle(l3, d3)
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
                            w[_WDL1, q] = -(de[0, q] * l1 + f12 * l2 + f13 * l3 + e[0] * w[0, q]
                                            + e12 * w[1, q] + e13 * w[2, q])
                            w[_WDL2, q] = -(f12 * l1 + de[1, q] * l2 + f23 * l3 + e12 * w[0, q]
                                            + e[1] * w[1, q] + e23 * w[2, q])
                            w[_WDL3, q] = -(f13 * l1 + f23 * l2 + de[2, q] * l3 + e13 * w[0, q]
                                            + e23 * w[1, q] + e[2] * w[2, q])
                else:  # normal projection: dl_i = (P deps P^T)_ii l_i, current l_i
                    dl1 = -e[0] * l1
                    dl2 = -e[1] * l2
                    dl3 = -e[2] * l3
                    if with_tangent:
                        for q in range(6):
                            w[_WDL1, q] = -(de[0, q] * l1 + e[0] * w[0, q])
                            w[_WDL2, q] = -(de[1, q] * l2 + e[1] * w[1, q])
                            w[_WDL3, q] = -(de[2, q] * l3 + e[2] * w[2, q])
                bad_a = False
                bad_b = False
                if alive_a:
                    d1, sa, ca, t1, slide_a, bad_a = _hex_step_rows(
                        l1, l2, dl1, dl2, d1, sa, ca, t1, kn, kt, mu, two_r, with_tangent,
                        w, _WL2, _WDL2, _WA)
                if alive_b:
                    d3, sb, cb, t3, slide_b, bad_b = _hex_step_rows(
                        l1, l3, dl1, dl3, d3, sb, cb, t3, kn, kt, mu, two_r, with_tangent,
                        w, _WL3, _WDL3, _WB)
                l1 += dl1
                l2 += dl2
                l3 += dl3
                if with_tangent:
                    for q in range(6):
                        w[0, q] += w[_WDL1, q]
                        w[1, q] += w[_WDL2, q]
                        w[2, q] += w[_WDL3, q]
                st, alive_a, alive_b, gone = opening(
                    st, alive_a, alive_b, bad_a, bad_b, l1, d1, ca, d3, cb, two_r, open_tol,
                    hexagon_wise, event_mode)
                if gone:
                    break
            if alive_a and slide_a:
                st |= SLIDE_A
            if alive_b and slide_b:
                st |= SLIDE_B
            store(state1, sb1, p, k, nk, so, l1, l2, l3, d1, t1, d3, t3, st)
            # meso-stress (17), local frame, diagonal
            s1 = 0.0
            s2 = 0.0
            s3 = 0.0
            if alive_a:
                a1, s2 = hex_stress(l1, d1, sa, ca, t1, kn, two_r)
                s1 += a1
            if alive_b:
                b1, s3 = hex_stress(l1, d3, sb, cb, t3, kn, two_r)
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
                    _hex_stress_d(l1, d1, sa, ca, t1, kn, w, _WA, two_r, dsa1, dsa2)
                if alive_b:
                    _hex_stress_d(l1, d3, sb, cb, t3, kn, w, _WB, two_r, dsa1, dsb2)
                for j in range(6):
                    r0 = wk * rot[k, 0, j]
                    r1 = wk * rot[k, 1, j]
                    r2 = wk * rot[k, 2, j]
                    for q in range(6):
                        tan[j, q] += r0 * dsa1[q] + r1 * dsa2[q] + r2 * dsb2[q]
        finish_point(deps, state0, state1, stress, tangent, p, ec, sig, tan, with_tangent)


@numba.njit(**_JIT_INLINE)
def store(state1, sb1, p, k, nk, so, l1, l2, l3, d1, t1, d3, t3, st):
    """Write one meso-structure's end state (layout module)."""
    state1[p, NX + NFIELDS * k + L1] = l1
    state1[p, NX + NFIELDS * k + L2] = l2
    state1[p, NX + NFIELDS * k + L3] = l3
    state1[p, NX + NFIELDS * k + D1] = d1
    state1[p, NX + NFIELDS * k + T1] = t1
    state1[p, NX + NFIELDS * k + D3] = d3
    state1[p, NX + NFIELDS * k + T3] = t3
    sb1[p, so + k] = np.uint8(st)


@numba.njit(**_JIT_INLINE)
def finish_point(deps, state0, state1, stress, tangent, p, ec, sig, tan, with_tangent):
    """The point's volume, strain and stress at the end of the step (V_m = V0 J,
    J = exp(-eps_v), eps_v compression positive; eq. 16 divided by V_m)."""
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
    sb = state.view(np.uint8)
    so = _sofs(nk)
    for p in range(n):
        sg = np.zeros(6)
        for k in range(nk):
            st = sb[p, so + k]
            if (st & BUCKLED) == BUCKLED:
                continue
            l1 = state[p, NX + NFIELDS * k + L1]
            s1 = 0.0
            s2 = 0.0
            s3 = 0.0
            if (st & BUCKLED_A) == 0:
                d1 = state[p, NX + NFIELDS * k + D1]
                s, c = start_angle(state[p, NX + NFIELDS * k + L2], d1)
                a1, s2 = hex_stress(l1, d1, s, c, state[p, NX + NFIELDS * k + T1], kn, two_r)
                s1 += a1
            if (st & BUCKLED_B) == 0:
                d3 = state[p, NX + NFIELDS * k + D3]
                s, c = start_angle(state[p, NX + NFIELDS * k + L3], d3)
                b1, s3 = hex_stress(l1, d3, s, c, state[p, NX + NFIELDS * k + T3], kn, two_r)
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
    sbv = state.view(np.uint8)
    so = _sofs(nk)
    deg = 180.0 / math.pi
    for p in range(n):
        buck = slide = flag = 0.0
        sa = sb = na = nb = 0.0
        for k in range(nk):
            st = np.int64(sbv[p, so + k])
            wk = weights[k] if wofs == 0 else state[p, wofs + k]
            if wofs > 0 and (st & BUCKLED) == BUCKLED:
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
                s, c = start_angle(state[p, NX + NFIELDS * k + L2], state[p, NX + NFIELDS * k + D1])
                sa += wk * deg * math.atan2(s, c)
                na += wk
            if alive_b:
                s, c = start_angle(state[p, NX + NFIELDS * k + L3], state[p, NX + NFIELDS * k + D3])
                sb += wk * deg * math.atan2(s, c)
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
    alone (the pool is what the living ones do not carry, see the renewal kernel).
    """
    n = state.shape[0]
    sb = state.view(np.uint8)
    so = _sofs(nk)
    total = 0
    for p in range(n):
        for k in range(nk):
            st = np.int64(sb[p, so + k])
            flags = st & (FLAG_A | FLAG_B)
            if flags == 0:
                continue
            st = (st | (flags >> 2)) & ~(FLAG_A | FLAG_B)
            if st & BUCKLED_A:
                st &= ~SLIDE_A
            if st & BUCKLED_B:
                st &= ~SLIDE_B
            sb[p, so + k] = np.uint8(st)
            total += 1
    return total


@numba.njit(**_JIT)
def pending_kernel(state, nk, counts):
    """``counts[p]`` = flagged (not yet committed) meso-structures at point p."""
    n = state.shape[0]
    sb = state.view(np.uint8)
    so = _sofs(nk)
    for p in range(n):
        c = 0
        for k in range(nk):
            if sb[p, so + k] & (FLAG_A | FLAG_B):
                c += 1
        counts[p] = c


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
update_kernel_threads = numba.njit(parallel=True, **_JIT)(
    _named(_update_general, "update_kernel_threads"))
