"""The renewal ``turnover``: meso-structures regained as the point is sheared (Numba).

Applied in place once per committed load step (:meth:`H3DMaterial.commit_renewal`);
H3D-NOTES and ``demos/report/critical_state.md`` give the mechanism and its
calibration. State layout: :mod:`h3d_fenicsx.law.layout` (the per-point weights and
the strain at the last renewal follow the status bytes).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from h3d_fenicsx.law.kernel import _JIT, _JIT_INLINE, _sofs, store, to_meso_sign
from h3d_fenicsx.law.layout import BUCKLED_A, D1, D3, E0, L1, L2, L3, N_REF, NFIELDS, NX, T1, T3
from h3d_fenicsx.law.parameters import E0_MIN

__all__ = ["DENSITY_EXPONENT", "E_DENSEST", "FORCE_FLOOR", "ISOTROPIC_ROUND_OFF", "N_REF", "P_REF",
           "alpha_of_void_ratio", "renewal_kernel"]

#: An increment whose deviator is below this times its mean normal strain is isotropic
#: (its deviator is round-off): it renews nothing. The material-point driver's isotropic
#: steps carry up to 3e-12 (the vectorised kernel's sums); a sheared step, 1e-3 and more.
ISOTROPIC_ROUND_OFF = 1e-10

# Opening-angle domain of eq. (20) (rad), for the inversion at the current void ratio.
_ALPHA_LO = math.radians(45.0)
_ALPHA_HI = math.acos((math.sqrt(7.0 / 3.0) - 1.0) / 2.0)
#: The densest void ratio of eq. (20) (alpha = 45 deg, the parameters' E0_MIN):
#: rearrangement needs free volume above it.
E_DENSEST = E0_MIN
#: Exponent m of the free-volume factor of rearrangement (fitted 0.665 twice in the
#: prototype; fixed, not a parameter).
DENSITY_EXPONENT = 2.0 / 3.0
#: Reference pressure of the critical state slope (Pa): the newcomers' void ratio is not
#: shifted at the mean overlap ``2 r_g P_REF / (kn / r_g)``.
P_REF = 100e3
#: Below this fraction of that overlap (a force level of about 25 kPa) the shift is that
#: of the fraction: ln(delta_bar / dref) has no lower bound as the stress vanishes, and a
#: stress-controlled start from the unloaded state would form newcomers ever denser the
#: finer it is stepped (e at 400 kPa 0.683 / 0.667 / 0.668 in 20 / 100 / 400 steps from
#: e0 0.70, against 0.691 with the floor).
FORCE_FLOOR = 0.25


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
def renewal_kernel(state, rot, w0, nk, gamma, chi, two_r, gam_v, lam, dref, oofs):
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

    Weights stay positive and ``sum w_k + P = 1``.

    The volumetric mechanism ``rearrangement`` (``oofs > 0``, the offset of the stored
    mean overlap; ``demos/report/volumetric.md``) adds two things:

    * rearrangement under compression: in every living meso-structure a further
      fraction ``f_v = min(1, <d eps_v>_+ / (gam_v eps_el) ((e - e_45) / (1 - e_45))^m)``
      of its population (at most ``1 - f``) is replaced by unloaded newcomers (overlap
      0, T = 0), with ``eps_el = delta_bar / 2 r_g`` the network's elastic strain,
      e_45 the densest void ratio of eq. (20) and ``m = DENSITY_EXPONENT``; so an
      isotropic or oedometric compression is partly plastic and unloading stays
      elastic;
    * the newcomers of every renewal are formed at the opening angle of
      ``e + lam ln(max(delta_bar, FORCE_FLOOR dref) / dref)`` instead of e (``dref``: the
      mean overlap at 100 kPa), which makes the critical state line fall with ln p;

    and stores ``delta_bar`` after the renewal at ``oofs``, the scale of the gradual
    buckling of the next steps (:mod:`h3d_fenicsx.law.kernel_lanes`). Returns the number
    of points renewed (a non-zero drive); the caller re-equilibrates them.
    """
    n = state.shape[0]
    so = _sofs(nk)
    sbv = state.view(np.uint8)
    wofs = so // 8 + (nk + 7) // 8  # the weights follow the status bytes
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
        if not deq > ISOTROPIC_ROUND_OFF * abs(tr3):
            deq = 0.0  # no deviator (below it: round-off of an isotropic increment)
            if oofs == 0:
                continue  # turnover alone renews nothing then
        e = (1.0 + state[p, E0]) * math.exp(-state[p, 0]) - 1.0
        living = 0.0
        acc = 0.0
        gsum = 0.0
        for k in range(nk):
            gk = 0.0
            for j in range(6):
                gk += rot[k, 0, j] * dev[j]
            g[k] = gk
            if gk > 0.0:
                gsum += w0[k] * gk
            if (sbv[p, so + k] & BUCKLED_A) == 0:  # meso buckling: both or none
                wk = state[p, wofs + k]
                living += wk
                acc += wk * ((two_r - state[p, NX + NFIELDS * k + D1])
                             + (two_r - state[p, NX + NFIELDS * k + D3]))
        dbar = 0.5 * acc / living if living > 0.0 else 0.0
        fv = 0.0
        if oofs > 0 and tr3 > 0.0 and dbar > 0.0:
            free = max((e - E_DENSEST) / (1.0 - E_DENSEST), 0.0)
            fv = min(1.0, 3.0 * tr3 * two_r / (gam_v * dbar) * free ** DENSITY_EXPONENT)
        if deq == 0.0 and fv == 0.0:
            state[p, oofs] = dbar  # (oofs > 0 here)
            continue
        total += 1
        if oofs > 0 and lam != 0.0:
            # newcomers looser under a higher force level; below FORCE_FLOOR dref the
            # shift is frozen (it would grow without bound towards the stress-free state)
            e += lam * math.log(max(dbar, FORCE_FLOOR * dref) / dref)
        alpha = alpha_of_void_ratio(e)
        s_new = math.sin(alpha)
        c_new = math.cos(alpha)
        ua1, ua2, _ = _fresh(s_new, c_new, 0.0, two_r)  # an unloaded newcomer
        pool = max(1.0 - living, 0.0)
        living1 = 0.0
        acc1 = 0.0
        rate = min(1.0, deq / gamma)
        gain = pool * rate if gsum > 0.0 else 0.0
        for k in range(nk):
            dw = gain * w0[k] * g[k] / gsum if (gain > 0.0 and g[k] > 0.0) else 0.0
            st = np.int64(sbv[p, so + k])
            if (st & BUCKLED_A) != 0:
                if dw > 0.0:  # rebirth of an empty orientation
                    l1, l2, d1 = _fresh(s_new, c_new, chi * dbar, two_r)
                    store(state, sbv, p, k, nk, so, l1, l2, l2, d1, 0.0, d1, 0.0, 0)
                    state[p, wofs + k] = dw
                    if oofs > 0:
                        living1 += dw
                        acc1 += dw * 2.0 * (two_r - d1)
                continue
            wk = state[p, wofs + k]
            f = min(1.0, dw / (wk + dw) + deq / gamma)
            d1 = state[p, NX + NFIELDS * k + D1]
            d3 = state[p, NX + NFIELDS * k + D3]
            la1, la2, _ = _fresh(s_new, c_new, two_r - d1, two_r)
            lb1, lb3, _ = _fresh(s_new, c_new, two_r - d3, two_r)
            b = NX + NFIELDS * k
            l1 = (1.0 - f) * state[p, b + L1] + f * 0.5 * (la1 + lb1)
            l2 = (1.0 - f) * state[p, b + L2] + f * la2
            l3 = (1.0 - f) * state[p, b + L3] + f * lb3
            t1 = (1.0 - f) * state[p, b + T1]
            t3 = (1.0 - f) * state[p, b + T3]
            fr = min(fv, 1.0 - f)
            if fr > 0.0:  # rearrangement: unloaded newcomers (overlap 0, T = 0)
                l1 += fr * (ua1 - state[p, b + L1])
                l2 += fr * (ua2 - state[p, b + L2])
                l3 += fr * (ua2 - state[p, b + L3])
                t1 -= fr * state[p, b + T1]
                t3 -= fr * state[p, b + T3]
                d1 = (1.0 - fr) * d1 + fr * two_r
                d3 = (1.0 - fr) * d3 + fr * two_r
            # eq. (8) across n: sin(alpha) = l2 / (2 d1) stays below 1 (the mixture of
            # two admissible hexagons may cross it by a hair)
            l2 = min(l2, 1.999998 * d1)
            l3 = min(l3, 1.999998 * d3)
            store(state, sbv, p, k, nk, so, l1, l2, l3, d1, t1, d3, t3, st)
            state[p, wofs + k] = wk + dw
            if oofs > 0:  # (the next steps' fading scale, below)
                living1 += wk + dw
                acc1 += (wk + dw) * ((two_r - d1) + (two_r - d3))
        if oofs > 0:  # the mean overlap after the renewal: the next steps' fading scale
            state[p, oofs] = 0.5 * acc1 / living1 if living1 > 0.0 else 0.0
    return total

