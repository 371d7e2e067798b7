"""Prototype material point of the 3D-H law with *renewal* of meso-structures.

One material point, loading axisymmetric about x1 (``axisym:NxM+sym`` sets of the
package), normal projection (H3D-NOTES §4). The hexagon update is the package's
implicit sub-step, called read-only from :mod:`h3d_fenicsx.law.hexagon` (``hex_step``,
``hex_stress``: eqs. 8, 9c, 11, A2-A4 with the corrections of H3D-NOTES §2); this module
adds, around it, the renewal mechanisms of ``README.md`` (same folder):

``MECH_NONE``     the published law (buckled meso-structures are lost for good);
``MECH_REFORM``   re-formation of a buckled meso-structure, after a rearrangement strain
                  ``gamma_r``, at the opening angle of the *current* void ratio (eq. 20
                  read at e), its contacts loaded at ``chi`` times the mean overlap of the
                  contacts of the current network;
``MECH_FABRIC``   evolving orientation weights: buckling moves a meso-structure's weight
                  to a pool of non-load-carrying grains; the pool is regained, at the rate
                  ``d(eps_q) / gamma_f``, by the orientations compressed by the deviatoric
                  strain increment, as fresh meso-structures (opening angle of the
                  current void ratio, the slot's own contact overlaps) mixed into the
                  population of a living orientation, or reborn in an empty one with
                  ``chi`` times the mean overlap (weights positive, summing to one);
``MECH_COLUMN``   new contacts inside the pattern: an inner grain (radius ``rho r_g``)
                  sits in the cage of each meso-structure; when the n-branch (grains 1-4)
                  has shortened to ``2 r_g (1 + rho)`` it touches grains 1 and 4 and a
                  column 1-c-4 (two contacts in series, stiffness kn / 2) carries a normal
                  force, capped at ``kappa`` times the force of the inclined contacts
                  (beyond that the inner grain is squeezed out sideways: the column slides);
``MECH_TURNOVER`` the fabric mechanism, plus a continuous renewal of every living
                  meso-structure: a fraction ``d(eps_q) / gamma_t`` of its population is
                  replaced, per increment, by fresh meso-structures at the opening angle of
                  the current void ratio (same mixing rule as the fabric gains);
``MECH_SLIDE``    (variant, not in the README's table) the same, but only meso-structures
                  with a sliding hexagon in their last step are renewed.

State (float64): ``slots[K, NS]`` per meso-structure: the package's 12 fields (l1 l2 l3
d1 sA cA T1 d3 sB cB T3 status, same meaning) and two more: ``W`` (its weight, fabric
mechanism; the set's weight otherwise) and ``G`` (rearrangement strain accumulated since
it buckled, re-formation; the column's plastic shortening, column mechanism); status bit
16 marks a meso-structure that slid in its last step (``MECH_SLIDE``). Per point
``pt[NP]``: eps_v (compression +), eps_a, eps_r (compression +), pool (weight of lost
meso-structures not regained yet).

Events. As in the package (event mode), a step keeps the buckled set frozen and only
flags hexagons that would open (status bits 4/8); :func:`commit` then buckles them and
applies the *discontinuous* renewals (re-formation), so a step's stress is a smooth
function of the increment. Continuous renewals (fabric gains, columns) happen inside
the step, in proportion to the increment. Signs: everything here is compression
positive (meso level convention).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from h3d_fenicsx.law.hexagon import hex_step as _hex_step
from h3d_fenicsx.law.hexagon import hex_stress as _hex_stress

NS = 14
L1, L2, L3, D1, SA, CA, T1, D3, SB, CB, T3, ST, W, G = range(NS)
NP = 4
EV, EA, ER, POOL = range(NP)
BUCKLED_A, BUCKLED_B, FLAG_A, FLAG_B = 1, 2, 4, 8
MECH_NONE, MECH_REFORM, MECH_FABRIC, MECH_COLUMN, MECH_TURNOVER, MECH_SLIDE = 0, 1, 2, 3, 4, 5
SLIDING = 16
MECH_NAMES = {"none": MECH_NONE, "reform": MECH_REFORM, "fabric": MECH_FABRIC,
              "column": MECH_COLUMN, "turnover": MECH_TURNOVER,
              "turnover_slide": MECH_SLIDE}

_JIT = dict(cache=True, nogil=True, fastmath=False, error_model="numpy")

ALPHA_MIN = math.radians(45.0)
ALPHA_MAX = math.acos((math.sqrt(7.0 / 3.0) - 1.0) / 2.0)


@numba.njit(**_JIT)
def e_of_alpha(a):
    """Eq. (20): void ratio of a meso-structure of opening angle a (rad)."""
    c = math.cos(a)
    return (-4.0 * c ** 3 - 6.0 * c ** 2 + 4.0 * c + 6.0) / math.pi - 1.0


@numba.njit(**_JIT)
def alpha_of_e(e):
    """Inverse of eq. (20) on [45 deg, 74.71 deg] (bisection), clamped to that domain."""
    lo = ALPHA_MIN
    hi = ALPHA_MAX
    if e <= e_of_alpha(lo):
        return lo
    if e >= e_of_alpha(hi):
        return hi
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if e_of_alpha(mid) < e:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


@numba.njit(**_JIT)
def fresh_sc(s, c, delta1, two_r):
    """:func:`fresh` from sin and cos of the opening angle: (l1, l2, d1)."""
    d1 = two_r - delta1
    d2 = two_r - delta1 * c
    return d2 + 2.0 * d1 * c, 2.0 * d1 * s, d1


@numba.njit(**_JIT)
def fresh(a, delta1, two_r):
    """A fresh hexagon at opening angle a with overlap delta1 on contact 1, T1 = 0.

    (9c) with T1 = 0 gives N2 = N1 cos(a): overlap delta2 = delta1 cos(a). Returns
    (l1, l2, d1, s, c): l1 = d2 + 2 d1 cos a, l2 = 2 d1 sin a (eq. 8).
    """
    s = math.sin(a)
    c = math.cos(a)
    d1 = two_r - delta1
    d2 = two_r - delta1 * c
    return d2 + 2.0 * d1 * c, 2.0 * d1 * s, d1, s, c


@numba.njit(**_JIT)
def mean_overlap(slots, two_r):
    """Weighted mean overlap of contacts 1 and 3 over the live hexagons."""
    acc = 0.0
    wsum = 0.0
    for k in range(slots.shape[0]):
        st = int(slots[k, ST])
        wk = slots[k, W]
        if (st & BUCKLED_A) == 0:
            acc += wk * (two_r - slots[k, D1])
            wsum += wk
        if (st & BUCKLED_B) == 0:
            acc += wk * (two_r - slots[k, D3])
            wsum += wk
    return acc / wsum if wsum > 0.0 else 0.0


@numba.njit(**_JIT)
def step(slots0, pt0, a, b, n1sq, t1sq, w1sq, w0, kn, kt, mu, two_r, v0, e0, mech, p1, p2,
         slots1, pt1):
    """One step of axial strain ``a`` and lateral strain ``b`` (compression +).

    Writes the end state into ``slots1``, ``pt1`` and returns ``(sigma_a, sigma_r,
    n_flagged)`` (compression +, Pa). ``p1, p2`` are the mechanism's two parameters.
    """
    nk = slots0.shape[0]
    for f in range(NP):
        pt1[f] = pt0[f]
    eps_v0 = pt0[EV]
    e_now = (1.0 + e0) * math.exp(-eps_v0) - 1.0
    deq = 2.0 / 3.0 * abs(a - b)  # deviatoric strain increment (axisymmetric)
    # fabric gains: the pool is regained at the rate deq / gamma_f, shared over ALL the
    # orientations (measure w0_k of the set) compressed by the deviatoric increment,
    # in proportion to g_k = <(a - b)(n1^2 - 1/3)>_+ (its deviatoric normal strain)
    fab = mech == MECH_FABRIC or mech == MECH_TURNOVER or mech == MECH_SLIDE
    gain = 0.0
    gsum = 0.0
    a_new = alpha_of_e(e_now) if fab else 0.0
    s_new = math.sin(a_new)
    c_new = math.cos(a_new)
    dbar = mean_overlap(slots0, two_r) if fab else 0.0
    if fab and pt0[POOL] > 0.0 and deq > 0.0:
        gain = pt0[POOL] * min(1.0, deq / p1)
        for k in range(nk):
            g = (a - b) * (n1sq[k] - 1.0 / 3.0)
            if g > 0.0:
                gsum += w0[k] * g
        if gsum <= 0.0:
            gain = 0.0
    pt1[POOL] = pt0[POOL] - gain
    sax = 0.0
    tr = 0.0
    nflag = 0
    for k in range(nk):
        for f in range(NS):
            slots1[k, f] = slots0[k, f]
        st = int(slots0[k, ST])
        alive_a = (st & BUCKLED_A) == 0
        alive_b = (st & BUCKLED_B) == 0
        gk = (a - b) * (n1sq[k] - 1.0 / 3.0)  # deviatoric normal strain along n
        if not (alive_a or alive_b):
            if mech == MECH_REFORM and gk > 0.0:
                slots1[k, G] = slots0[k, G] + gk  # rearrangement in compressed directions
            elif gain > 0.0 and gk > 0.0:
                # rebirth of an empty orientation with the weight it gains (continuous)
                dw = gain * w0[k] * gk / gsum
                l1, l2, d1, s, c = fresh(a_new, p2 * dbar, two_r)
                slots1[k, L1] = l1
                slots1[k, L2] = l2
                slots1[k, L3] = l2
                slots1[k, D1] = d1
                slots1[k, SA] = s
                slots1[k, CA] = c
                slots1[k, T1] = 0.0
                slots1[k, D3] = d1
                slots1[k, SB] = s
                slots1[k, CB] = c
                slots1[k, T3] = 0.0
                slots1[k, ST] = 0.0
                slots1[k, W] = dw
                x1, x2 = _hex_stress(l1, d1, s, c, 0.0, kn, two_r)
                sax += dw * (2.0 * x1 * n1sq[k] + x2 * (t1sq[k] + w1sq[k]))
                tr += dw * 2.0 * (x1 + x2)
            continue
        l1 = slots0[k, L1]
        l2 = slots0[k, L2]
        l3 = slots0[k, L3]
        d1 = slots0[k, D1]
        sa = slots0[k, SA]
        ca = slots0[k, CA]
        t1 = slots0[k, T1]
        d3 = slots0[k, D3]
        sb = slots0[k, SB]
        cb = slots0[k, CB]
        t3 = slots0[k, T3]
        wk = slots0[k, W]
        f = 0.0
        dw = 0.0
        if gain > 0.0 and gk > 0.0:
            dw = gain * w0[k] * gk / gsum
            f = dw / (wk + dw)
        if mech == MECH_TURNOVER:
            f = min(1.0, f + deq / p1)  # turnover: a fraction deq / gamma_t is renewed
        elif mech == MECH_SLIDE and (st & SLIDING):
            f = min(1.0, f + deq / p1)  # only meso-structures that slid in the last step
        if f > 0.0:
            # newcomers F(alpha_e, the slot's own overlaps) mixed into its population
            la1, la2, dn1 = fresh_sc(s_new, c_new, two_r - d1, two_r)
            lb1, lb3, dn3 = fresh_sc(s_new, c_new, two_r - d3, two_r)
            l1 = (1.0 - f) * l1 + f * 0.5 * (la1 + lb1)
            l2 = (1.0 - f) * l2 + f * la2
            l3 = (1.0 - f) * l3 + f * lb3
            d1 = (1.0 - f) * d1 + f * dn1
            d3 = (1.0 - f) * d3 + f * dn3
            t1 = (1.0 - f) * t1
            t3 = (1.0 - f) * t3
            sa = min(0.5 * l2 / d1, 0.999999)
            ca = math.sqrt(1.0 - sa * sa)
            sb = min(0.5 * l3 / d3, 0.999999)
            cb = math.sqrt(1.0 - sb * sb)
            wk += dw
        en = b + (a - b) * n1sq[k]
        et = b + (a - b) * t1sq[k]
        ew = b + (a - b) * w1sq[k]
        dl1 = -en * l1
        dl2 = -et * l2
        dl3 = -ew * l3
        bad_a = False
        bad_b = False
        sl_a = False
        sl_b = False
        if alive_a:
            d1, sa, ca, t1, sl_a, bad_a, _, _ = _hex_step(l1, l2, dl1, dl2, d1, sa, ca, t1, kn,
                                                          kt, mu, two_r)
        if alive_b:
            d3, sb, cb, t3, sl_b, bad_b, _, _ = _hex_step(l1, l3, dl1, dl3, d3, sb, cb, t3, kn,
                                                          kt, mu, two_r)
        st &= ~SLIDING
        if sl_a or sl_b:
            st |= SLIDING
        l1 += dl1
        l2 += dl2
        l3 += dl3
        tol = -1e-12 * two_r
        open_a = alive_a and (bad_a or two_r - d1 < tol or two_r - (l1 - 2.0 * d1 * ca) < tol)
        open_b = alive_b and (bad_b or two_r - d3 < tol or two_r - (l1 - 2.0 * d3 * cb) < tol)
        if open_a or open_b:  # meso buckling: flag both (event mode)
            st |= FLAG_A | FLAG_B
            nflag += 1
        slots1[k, L1] = l1
        slots1[k, L2] = l2
        slots1[k, L3] = l3
        slots1[k, D1] = d1
        slots1[k, SA] = sa
        slots1[k, CA] = ca
        slots1[k, T1] = t1
        slots1[k, D3] = d3
        slots1[k, SB] = sb
        slots1[k, CB] = cb
        slots1[k, T3] = t3
        slots1[k, ST] = float(st)
        slots1[k, W] = wk
        s1 = 0.0
        s2 = 0.0
        s3 = 0.0
        if alive_a:
            x, s2 = _hex_stress(l1, d1, sa, ca, t1, kn, two_r)
            s1 += x
        if alive_b:
            x, s3 = _hex_stress(l1, d3, sb, cb, t3, kn, two_r)
            s1 += x
        if mech == MECH_COLUMN:
            # inner grain of radius rho r_g: contact with grains 1 and 4 when
            # l1 < 2 r (1 + rho); column force (kn/2) (closure - plastic shortening G),
            # capped at kappa N1 (mean of the inclined contacts of A and B)
            gp = slots0[k, G]
            clos = two_r * (1.0 + p1) - l1
            nc = 0.0
            if clos > gp:
                nc = 0.5 * kn * (clos - gp)
                cap = p2 * 0.5 * kn * ((two_r - d1) + (two_r - d3))
                if nc > cap:
                    gp = clos - cap / (0.5 * kn)
                    nc = cap
            elif clos < 0.0:
                gp = 0.0  # the cage has opened again: the inner grain is free
            else:
                gp = min(gp, clos)
            slots1[k, G] = gp
            s1 += nc * l1
        sax += wk * (s1 * n1sq[k] + s2 * t1sq[k] + s3 * w1sq[k])
        tr += wk * (s1 + s2 + s3)
    eps_v = eps_v0 + a + 2.0 * b
    pt1[EV] = eps_v
    pt1[EA] = pt0[EA] + a
    pt1[ER] = pt0[ER] + b
    inv_vm = math.exp(eps_v) / v0
    sax *= inv_vm
    srad = 0.5 * (tr * inv_vm - sax)
    return sax, srad, nflag


@numba.njit(**_JIT)
def commit(slots, pt, e0, two_r, mech, p1, p2):
    """Apply the discontinuous events in place: buckling of flagged meso-structures and
    (re-formation) the re-forming of buckled ones whose rearrangement strain reached
    ``gamma_r = p1``. Returns ``(n_buckled, n_reformed)``."""
    nk = slots.shape[0]
    nb = 0
    nr = 0
    for k in range(nk):
        st = int(slots[k, ST])
        if st & (FLAG_A | FLAG_B):
            slots[k, ST] = float(BUCKLED_A | BUCKLED_B)
            slots[k, G] = 0.0
            nb += 1
            if mech == MECH_FABRIC or mech == MECH_TURNOVER or mech == MECH_SLIDE:
                pt[POOL] += slots[k, W]
                slots[k, W] = 0.0
    if mech == MECH_REFORM:
        e_now = (1.0 + e0) * math.exp(-pt[EV]) - 1.0
        a_new = alpha_of_e(e_now)
        delta = p2 * mean_overlap(slots, two_r)
        for k in range(nk):
            if int(slots[k, ST]) == (BUCKLED_A | BUCKLED_B) and slots[k, G] >= p1:
                l1, l2, d1, s, c = fresh(a_new, delta, two_r)
                slots[k, L1] = l1
                slots[k, L2] = l2
                slots[k, L3] = l2
                slots[k, D1] = d1
                slots[k, SA] = s
                slots[k, CA] = c
                slots[k, T1] = 0.0
                slots[k, D3] = d1
                slots[k, SB] = s
                slots[k, CB] = c
                slots[k, T3] = 0.0
                slots[k, ST] = 0.0
                slots[k, G] = 0.0
                nr += 1
    return nb, nr


def initial_state(weights, alpha0, two_r):
    """Stress-free meso-structures at alpha0 (H3D-NOTES §4), weights of the set."""
    nk = weights.shape[0]
    slots = np.zeros((nk, NS))
    l1, l2, d1, s, c = fresh(alpha0, 0.0, two_r)
    slots[:, L1] = l1
    slots[:, L2] = l2
    slots[:, L3] = l2
    slots[:, D1] = d1
    slots[:, SA] = s
    slots[:, CA] = c
    slots[:, D3] = d1
    slots[:, SB] = s
    slots[:, CB] = c
    slots[:, W] = weights
    return slots, np.zeros(NP)
