"""Prototype material point of the 3D-H law with ``turnover`` and volumetric mechanisms.

One material point, loading axisymmetric about x1 (``axisym:NxM+sym`` sets), normal
projection (H3D-NOTES §4), one sub-step per step, event mode (a step keeps the buckled
set frozen and only flags the meso-structures that would open; :func:`commit` buckles
them). The hexagon update is written out here (not imported from the package) with a
general normal contact law, so that the package can serve as the check of the
mechanism-off case (``check_off.py``: same numbers to round-off).

Everything is compression positive (meso level). Equation numbers: Xiong, Nicot & Yin
(2017); (9c) with G2 = T1 and the implicit sub-step as in H3D-NOTES §2.

Mechanisms (``README.md`` has the equations and the physics), all off when their
parameters are zero, in which case the law is the published one plus ``turnover``
exactly as the package computes it:

* ``hertz`` (``hz_ref``, ``hz_exp``): contacts stiffen with their overlap delta,
  N(delta) = kn delta (delta / delta_r + eps)^n (delta_r = hz_ref 2 r_g, n = hz_exp;
  eps = 1e-2 keeps a finite stiffness at the stress-free start), a potential force
  (energy consistent); the tangential stiffness scales alike, kt (delta_1 / delta_r +
  eps)^n (Mindlin: kt proportional to the contact radius);
* ``compress`` (``gam_v``, ``chi_v``): the turnover renewal is also driven by the
  compressive volumetric strain: a fraction <d eps_v>_+ / gam_v of every living
  meso-structure is replaced by fresh ones at the opening angle of the current void
  ratio (eq. 20 read at e) whose contacts carry ``chi_v`` times its own overlaps;
  ``cap`` is the same with the drive <d eps_v - d eps_q>_+ (compression in excess of
  the shear: compression-dominated paths only); ``compress_n`` / ``cap_n`` the same
  with gam_v in units of the network's elastic strain (mean overlap / 2 r_g), so that
  the relaxation per unit strain scales as the contact stiffness (no limit stress);
* ``pren`` (``cs_lam``, ``cs_ref``): the renewal angle (eq. 20) read at
  e + cs_lam ln(delta_bar / (cs_ref 2 r_g)) instead of e (a pressure-dependent
  critical state line; delta_bar the mean overlap, the network's force level);
* ``gradual`` (``rho``): a meso-structure's weight in the average (16) is removed
  gradually as its weakest contact unloads: s = S(min(delta_1, delta_2, delta_3,
  delta_4) / (rho delta_bar)), S(x) = 3x^2 - 2x^3 on [0, 1] (delta_bar the mean
  overlap of the contacts 1, 3 at the start of the step), instead of at once when a
  contact opens.

State (float64): ``slots[K, NS]``: the package's 12 fields per meso-structure (l1 l2 l3
d1 sA cA T1 d3 sB cB T3 status) and ``W``, the per-point weight of the package's
renewal block (13 doubles, 0 more than the package's ``turnover`` layout). Per point
``pt[NP]``: eps_v, eps_a, eps_r (compression +) and the axial and radial strain at the
last renewal (the package keeps the total strain there).
"""

from __future__ import annotations

import math

import numba
import numpy as np

NS = 13
L1, L2, L3, D1, SA, CA, T1, D3, SB, CB, T3, ST, W = range(NS)
NP = 5
EV, EA, ER, RA, RR = range(NP)
BUCKLED_A, BUCKLED_B, FLAG_A, FLAG_B, SLIDE_A, SLIDE_B = 1, 2, 4, 8, 16, 32
#: mechanism parameters, ``mp`` array: Hertz reference overlap / 2 r_g and exponent,
#: gradual-buckling range rho, compression renewal strain gam_v and load chi_v, and the
#: variant bits CAP (1: the compression drive is <d eps_v - d eps_q>_+; 2: gam_v is in
#: units of the network's elastic strain, mean overlap / 2 r_g; see ``renew``) and the
#: exponent DEN_M of the free-volume factor ((e - e_45) / (1 - e_45))^m of the drive;
#: ``pren``: the renewal angle read at e + CS_LAM ln(delta_bar / (CS_REF 2 r_g)).
HZ_REF, HZ_EXP, RHO, GAM_V, CHI_V, CAP, DEN_M, CS_LAM, CS_REF = range(9)
N_MP = 9
#: Void ratio of eq. (20) at 45 deg, the densest packing of the model.
E_45 = (-4.0 * 0.5 ** 1.5 - 3.0 + 4.0 * 0.5 ** 0.5 + 6.0) / math.pi - 1.0
HZ_EPS = 1e-2
BALANCE_TOL = 1e-14
BALANCE_MAXIT = 25
ALPHA_LO = math.radians(45.0)
ALPHA_HI = math.acos((math.sqrt(7.0 / 3.0) - 1.0) / 2.0)

_JIT = dict(cache=True, nogil=True, fastmath=False, error_model="numpy")
_JI = dict(_JIT, inline="always")


@numba.njit(**_JI)
def contact(delta, kn, dr, ne):
    """Normal force and its derivative at the overlap ``delta`` (eq. A2 generalised).

    ne = 0: kn delta (the published linear law). ne > 0: kn delta (delta/dr + eps)^ne,
    continued linearly (secant stiffness at 0) for delta < 0, where the contact opens."""
    if ne == 0.0:
        return kn * delta, kn
    if delta > 0.0:
        x = delta / dr + HZ_EPS
        w = x ** ne
        return kn * delta * w, kn * w + kn * delta * ne * w / (x * dr)
    w = HZ_EPS ** ne
    return kn * w * delta, kn * w


@numba.njit(**_JI)
def kt_scale(delta, dr, ne):
    """Mindlin: the tangential stiffness scales as the secant normal stiffness."""
    if ne == 0.0:
        return 1.0
    return (max(delta, 0.0) / dr + HZ_EPS) ** ne


@numba.njit(**_JI)
def _balance(x, l1n, l2n, d1, s, c, t1, kn, kte, mu, two_r, slide, xi, dr, ne):
    """Residual of (9c), N2' - N1' c' - T1' (1 + s'), at d1' = x, and its derivative."""
    sn = 0.5 * l2n / x
    q = 1.0 - sn * sn
    if q <= 0.0:
        return 0.0, 1.0, sn, 0.0, t1, 0.0, True
    cn = math.sqrt(q)
    n1, k1 = contact(two_r - x, kn, dr, ne)
    n2, k2 = contact(two_r - (l1n - 2.0 * x * cn), kn, dr, ne)
    if slide:
        tn = xi * mu * n1
        tx = -xi * mu * k1
    else:
        tn = t1 + kte * d1 * (sn * c - cn * s)
        tx = -kte * d1 * sn * (c + s * sn / cn) / x
    r = n2 - n1 * cn - tn * (1.0 + sn)
    rx = (k2 * (2.0 * cn + 2.0 * sn * sn / cn) + k1 * cn - n1 * sn * sn / (cn * x)
          - tx * (1.0 + sn) + tn * sn / x)
    return r, rx, sn, cn, tn, tx, False


@numba.njit(**_JI)
def _solve(x, l1n, l2n, d1, s, c, t1, kn, kte, mu, two_r, slide, xi, dr, ne):
    tol = BALANCE_TOL * two_r
    for it in range(BALANCE_MAXIT):
        r, rx, sn, cn, tn, tx, bad = _balance(x, l1n, l2n, d1, s, c, t1, kn, kte, mu, two_r,
                                              slide, xi, dr, ne)
        if bad:
            return x, sn, cn, tn, True
        dx = -r / rx
        if abs(dx) <= tol or (it == BALANCE_MAXIT - 1 and abs(dx) <= 100.0 * tol):
            return x, sn, cn, tn, False
        x += dx
    return math.nan, math.nan, math.nan, math.nan, False


@numba.njit(**_JI)
def _predictor(dl1, dl2, d1, s, c, t1, kn, kte, mu, two_r, slide, xi, dr, ne):
    """Explicit d1 from the 3x3 system (11) (App. B), kn = the tangent at contact 1."""
    n1, k1 = contact(two_r - d1, kn, dr, ne)
    f2 = n1 * s - t1 * c  # eq. (9b)
    if slide:
        fp = f2 / k1
        det = 2.0 * d1 * (c * c + 2.0) + 2.0 * d1 * c * xi * mu * (1.0 + s) - 2.0 * s * fp
    else:
        fp = (f2 - kte * d1 * (1.0 + s)) / k1
        det = 2.0 * d1 * (c * c + 2.0) - 2.0 * s * fp
    return d1 + (2.0 * d1 * c * dl1 + (2.0 * d1 * s - fp) * dl2) / det


@numba.njit(**_JI)
def hex_step(l1, l2, dl1, dl2, d1, s, c, t1, kn, kt, mu, two_r, dr, ne):
    """One implicit sub-step of a hexagon: elastic trial, Coulomb check, sliding.

    Returns (d1, s, c, T1, sliding, bad)."""
    kte = kt * kt_scale(two_r - d1, dr, ne)
    l1n = l1 + dl1
    l2n = l2 + dl2
    x0 = _predictor(dl1, dl2, d1, s, c, t1, kn, kte, mu, two_r, False, 0.0, dr, ne)
    x, sn, cn, tn, bad = _solve(x0, l1n, l2n, d1, s, c, t1, kn, kte, mu, two_r, False, 0.0,
                                dr, ne)
    xi = 0.0
    slide = False
    if not bad:
        n1, _ = contact(two_r - x, kn, dr, ne)
        slide = abs(tn) > mu * n1
    if slide:
        xi = 1.0 if tn >= 0.0 else -1.0
        x0 = _predictor(dl1, dl2, d1, s, c, t1, kn, kte, mu, two_r, True, xi, dr, ne)
        x, sn, cn, tn, bad = _solve(x0, l1n, l2n, d1, s, c, t1, kn, kte, mu, two_r, True, xi,
                                    dr, ne)
    if bad:
        x = x0
        sn = 0.5 * l2n / x
        cn = math.sqrt(max(1.0 - sn * sn, 1e-300))
        if slide:
            n1, _ = contact(two_r - x, kn, dr, ne)
            tn = xi * mu * n1
        else:
            tn = t1
    return x, sn, cn, tn, slide, bad


@numba.njit(**_JI)
def hex_stress(l1, d1, s, c, t1, kn, two_r, dr, ne):
    """Meso-stress of one hexagon, eq. (17): (contribution to sigma_nn, sigma_tt)."""
    d2 = l1 - 2.0 * d1 * c
    n1, _ = contact(two_r - d1, kn, dr, ne)
    n2, _ = contact(two_r - d2, kn, dr, ne)
    a = 4.0 * d1 * (n1 * c + t1 * s)
    b = 4.0 * d1 * (n1 * s - t1 * c)
    return a * c + 2.0 * n2 * d2, b * s


@numba.njit(**_JI)
def smooth_weight(dmin, dref, rho):
    """Gradual buckling: the standing fraction of a meso-structure's population."""
    if rho <= 0.0 or dref <= 0.0:
        return 1.0
    x = dmin / (rho * dref)
    if x >= 1.0:
        return 1.0
    if x <= 0.0:
        return 0.0
    return x * x * (3.0 - 2.0 * x)


@numba.njit(**_JIT)
def mean_overlap(slots, two_r):
    """The package's delta_bar: weighted mean overlap of contacts 1 and 3, living ones."""
    acc = 0.0
    living = 0.0
    for k in range(slots.shape[0]):
        if (int(slots[k, ST]) & BUCKLED_A) == 0:
            wk = slots[k, W]
            living += wk
            acc += wk * ((two_r - slots[k, D1]) + (two_r - slots[k, D3]))
    return 0.5 * acc / living if living > 0.0 else 0.0


@numba.njit(**_JIT)
def step(slots0, pt0, a, b, n1sq, t1sq, w1sq, kn, kt, mu, two_r, v0, mp, slots1, pt1):
    """One step of axial strain ``a`` and lateral strain ``b`` (compression +).

    The buckled set of ``slots0`` is frozen (event mode): an opening meso-structure is
    flagged (both hexagons, meso buckling). Returns (sigma_a, sigma_r, n_flagged) in Pa,
    compression +, the axisymmetric average of (16)."""
    nk = slots0.shape[0]
    for f in range(NP):
        pt1[f] = pt0[f]
    dr = mp[HZ_REF] * two_r
    ne = mp[HZ_EXP] if mp[HZ_REF] > 0.0 else 0.0
    rho = mp[RHO]
    dbar = mean_overlap(slots0, two_r) if rho > 0.0 else 0.0
    tol = -1e-12 * two_r
    sax = 0.0
    tr = 0.0
    nflag = 0
    for k in range(nk):
        for f in range(NS):
            slots1[k, f] = slots0[k, f]
        st = int(slots0[k, ST])
        alive_a = (st & BUCKLED_A) == 0
        alive_b = (st & BUCKLED_B) == 0
        if not (alive_a or alive_b):
            continue
        st &= ~(SLIDE_A | SLIDE_B)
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
        en = b + (a - b) * n1sq[k]
        et = b + (a - b) * t1sq[k]
        ew = b + (a - b) * w1sq[k]
        dl1 = -en * l1
        dl2 = -et * l2
        dl3 = -ew * l3
        bad_a = False
        bad_b = False
        if alive_a:
            d1, sa, ca, t1, sl, bad_a = hex_step(l1, l2, dl1, dl2, d1, sa, ca, t1, kn, kt, mu,
                                                 two_r, dr, ne)
            if sl:
                st |= SLIDE_A
        if alive_b:
            d3, sb, cb, t3, sl, bad_b = hex_step(l1, l3, dl1, dl3, d3, sb, cb, t3, kn, kt, mu,
                                                 two_r, dr, ne)
            if sl:
                st |= SLIDE_B
        l1 += dl1
        l2 += dl2
        l3 += dl3
        open_a = alive_a and (bad_a or two_r - d1 < tol or two_r - (l1 - 2.0 * d1 * ca) < tol)
        open_b = alive_b and (bad_b or two_r - d3 < tol or two_r - (l1 - 2.0 * d3 * cb) < tol)
        if open_a or open_b:
            if alive_a:
                st |= FLAG_A
            if alive_b:
                st |= FLAG_B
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
        s1 = 0.0
        s2 = 0.0
        s3 = 0.0
        if alive_a:
            x, s2 = hex_stress(l1, d1, sa, ca, t1, kn, two_r, dr, ne)
            s1 += x
        if alive_b:
            x, s3 = hex_stress(l1, d3, sb, cb, t3, kn, two_r, dr, ne)
            s1 += x
        wk = slots0[k, W]
        if rho > 0.0:
            dmin = min(two_r - d1, two_r - (l1 - 2.0 * d1 * ca),
                       two_r - d3, two_r - (l1 - 2.0 * d3 * cb))
            wk *= smooth_weight(dmin, dbar, rho)
        sax += wk * (s1 * n1sq[k] + s2 * t1sq[k] + s3 * w1sq[k])
        tr += wk * (s1 + s2 + s3)
    eps_v = pt0[EV] + a + 2.0 * b
    pt1[EV] = eps_v
    pt1[EA] = pt0[EA] + a
    pt1[ER] = pt0[ER] + b
    inv_vm = math.exp(eps_v) / v0
    sax *= inv_vm
    return sax, 0.5 * (tr * inv_vm - sax), nflag


@numba.njit(**_JIT)
def commit(slots):
    """Buckle every flagged meso-structure in place (the package's commit_kernel)."""
    nb = 0
    for k in range(slots.shape[0]):
        st = int(slots[k, ST])
        flags = st & (FLAG_A | FLAG_B)
        if flags == 0:
            continue
        st = (st | (flags >> 2)) & ~(FLAG_A | FLAG_B)
        if st & BUCKLED_A:
            st &= ~SLIDE_A
        if st & BUCKLED_B:
            st &= ~SLIDE_B
        slots[k, ST] = float(st)
        nb += 1
    return nb


@numba.njit(**_JI)
def _e_of_cos(c):
    """Eq. (20)."""
    return (-4.0 * c * c * c - 6.0 * c * c + 4.0 * c + 6.0) / math.pi - 1.0


@numba.njit(**_JIT)
def alpha_of_e(e):
    """Eq. (20) inverted (bisection), clamped to [45, 74.71] deg."""
    lo = ALPHA_LO
    hi = ALPHA_HI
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


@numba.njit(**_JI)
def fresh(s, c, delta, two_r):
    """Fresh hexagon, overlap delta on contact 1, T1 = 0 (N2 = N1 cos alpha for linear
    contacts; the next step restores (9c) for the others): (l1, l2, d1)."""
    d1 = two_r - delta
    d2 = two_r - delta * c
    return d2 + 2.0 * d1 * c, 2.0 * d1 * s, d1


@numba.njit(**_JIT)
def renew(slots, pt, e0, gamma, chi, two_r, n1sq, w0, mp):
    """The package's ``turnover`` renewal (once per committed step, after the events),
    plus the compression-driven part of ``compress``. Returns 1 if anything was renewed."""
    da = pt[EA] - pt[RA]
    db = pt[ER] - pt[RR]
    pt[RA] = pt[EA]
    pt[RR] = pt[ER]
    tr3 = (da + 2.0 * db) / 3.0
    deq = math.sqrt(2.0 / 3.0 * ((da - tr3) ** 2 + 2.0 * (db - tr3) ** 2))
    gam_v = mp[GAM_V]
    fv = 0.0
    if gam_v > 0.0:
        # compression drive: <d eps_v>_+, or (CAP) <d eps_v - d eps_q>_+, the compaction
        # in excess of the shear (active on compression-dominated paths only: isotropic,
        # oedometric; not in drained shear, where turnover renews already)
        variant = int(mp[CAP])
        dv = 3.0 * tr3 - (deq if (variant & 1) else 0.0)
        if dv > 0.0:
            if variant & 2:
                # normalised: gam_v in units of the network's elastic strain, the mean
                # overlap / 2 r_g (so that the relaxation per unit strain scales as the
                # stiffness, not as the stress: no limit stress)
                eel = mean_overlap(slots, two_r) / two_r
                dv /= gam_v * eel if eel > 0.0 else 1e-300
            else:
                dv /= gam_v
            if mp[DEN_M] != 0.0:
                # rearrangement needs free volume: the drive grows with e above the
                # densest packing of the model (eq. 20 at 45 deg)
                e_now = (1.0 + e0) * math.exp(-pt[EV]) - 1.0
                dv *= max((e_now - E_45) / (1.0 - E_45), 0.0) ** mp[DEN_M]
            fv = min(1.0, dv)
    if not deq > 1e-12 * abs(tr3):
        deq = 0.0
        if fv == 0.0:
            return 0
    chi_v = mp[CHI_V]
    nk = slots.shape[0]
    e = (1.0 + e0) * math.exp(-pt[EV]) - 1.0
    if mp[CS_LAM] != 0.0:
        # pren: newcomers formed at a looser geometry the higher the force level of the
        # network (delta_bar, the mean overlap: a proxy of p), a pressure-dependent e_c
        db_now = mean_overlap(slots, two_r)
        if db_now > 0.0:
            e += mp[CS_LAM] * math.log(db_now / (mp[CS_REF] * two_r))
    alpha = alpha_of_e(e)
    s_new = math.sin(alpha)
    c_new = math.cos(alpha)
    living = 0.0
    acc = 0.0
    gsum = 0.0
    for k in range(nk):
        gk = (da - db) * (n1sq[k] - 1.0 / 3.0)
        if gk > 0.0:
            gsum += w0[k] * gk
        if (int(slots[k, ST]) & BUCKLED_A) == 0:
            wk = slots[k, W]
            living += wk
            acc += wk * ((two_r - slots[k, D1]) + (two_r - slots[k, D3]))
    pool = max(1.0 - living, 0.0)
    dbar = 0.5 * acc / living if living > 0.0 else 0.0
    rate = min(1.0, deq / gamma)
    gain = pool * rate if gsum > 0.0 else 0.0
    for k in range(nk):
        gk = (da - db) * (n1sq[k] - 1.0 / 3.0)
        dw = gain * w0[k] * gk / gsum if (gain > 0.0 and gk > 0.0) else 0.0
        st = int(slots[k, ST])
        if (st & BUCKLED_A) != 0:
            if dw > 0.0:
                l1, l2, d1 = fresh(s_new, c_new, chi * dbar, two_r)
                slots[k, L1] = l1
                slots[k, L2] = l2
                slots[k, L3] = l2
                slots[k, D1] = d1
                slots[k, SA] = s_new
                slots[k, CA] = c_new
                slots[k, T1] = 0.0
                slots[k, D3] = d1
                slots[k, SB] = s_new
                slots[k, CB] = c_new
                slots[k, T3] = 0.0
                slots[k, ST] = 0.0
                slots[k, W] = dw
            continue
        wk = slots[k, W]
        f = min(1.0, dw / (wk + dw) + deq / gamma)
        g = min(fv, 1.0 - f)  # compression part (newcomers with chi_v x own overlaps)
        d1 = slots[k, D1]
        d3 = slots[k, D3]
        la1, la2, _ = fresh(s_new, c_new, two_r - d1, two_r)
        lb1, lb3, _ = fresh(s_new, c_new, two_r - d3, two_r)
        l1 = (1.0 - f) * slots[k, L1] + f * 0.5 * (la1 + lb1)
        l2 = (1.0 - f) * slots[k, L2] + f * la2
        l3 = (1.0 - f) * slots[k, L3] + f * lb3
        t1 = (1.0 - f) * slots[k, T1]
        t3 = (1.0 - f) * slots[k, T3]
        if g > 0.0:
            va1, va2, vd1 = fresh(s_new, c_new, chi_v * (two_r - d1), two_r)
            vb1, vb3, vd3 = fresh(s_new, c_new, chi_v * (two_r - d3), two_r)
            l1 += g * (0.5 * (va1 + vb1) - slots[k, L1])
            l2 += g * (va2 - slots[k, L2])
            l3 += g * (vb3 - slots[k, L3])
            t1 -= g * slots[k, T1]
            t3 -= g * slots[k, T3]
            d1 = (1.0 - g) * d1 + g * vd1
            d3 = (1.0 - g) * d3 + g * vd3
        sa = min(0.5 * l2 / d1, 0.999999)
        sb = min(0.5 * l3 / d3, 0.999999)
        slots[k, L1] = l1
        slots[k, L2] = l2
        slots[k, L3] = l3
        slots[k, D1] = d1
        slots[k, SA] = sa
        slots[k, CA] = math.sqrt(1.0 - sa * sa)
        slots[k, T1] = t1
        slots[k, D3] = d3
        slots[k, SB] = sb
        slots[k, CB] = math.sqrt(1.0 - sb * sb)
        slots[k, T3] = t3
        slots[k, W] = wk + dw
    return 1


def initial_state(weights, alpha0_rad, two_r):
    """Stress-free meso-structures at alpha0 (H3D-NOTES §4), the set's weights."""
    nk = weights.shape[0]
    slots = np.zeros((nk, NS))
    s, c = math.sin(alpha0_rad), math.cos(alpha0_rad)
    slots[:, L1] = two_r * (1.0 + 2.0 * c)
    slots[:, L2] = 2.0 * two_r * s
    slots[:, L3] = 2.0 * two_r * s
    slots[:, D1] = two_r
    slots[:, SA] = s
    slots[:, CA] = c
    slots[:, D3] = two_r
    slots[:, SB] = s
    slots[:, CB] = c
    slots[:, W] = weights
    return slots, np.zeros(NP)
