"""Plain vectorised NumPy version of the 3D-H update (stress only, normal projection).

The same algorithm and state layout (:mod:`h3d_fenicsx.law.layout`, the published
law's: no renewal block) as :mod:`h3d_fenicsx.law.kernel`, written
independently with whole-array operations over the orientations of one point. It is
the comparison of ``demos/benchmark_kernel.py`` and an independent check of the Numba
kernel in the tests; it is not meant for production use.
"""

from __future__ import annotations

import numpy as np

from h3d_fenicsx.law import layout as _k


def _end_geometry(x, l2n):
    sn = 0.5 * l2n / x
    q = 1.0 - sn * sn
    return sn, np.sqrt(np.where(q > 0.0, q, 1e-300)), q <= 0.0


def _balanced_d1(x, l1n, l2n, d1, s, c, t1, kn, kt, mu, two_r, xi):
    """d1 at the end of the sub-step from the balance row (9c), Newton on all at once.

    ``xi`` = 0 for the elastic trial (T1' = T1 + kt d1 sin(alpha' - alpha)), +-1 for
    sliding (T1' = xi tan(phi_g) N1'). Returns ``(x, T1', bad)``.
    """
    elastic = xi == 0.0
    for _ in range(25):
        sn, cn, bad = _end_geometry(x, l2n)
        t_el = t1 + kt * d1 * (sn * c - cn * s)
        tn = np.where(elastic, t_el, xi * mu * kn * (two_r - x))
        dsn = -sn / x  # d s' / d x, then d c' / d x = -s' ds' / c'
        dcn = -sn * dsn / cn
        dtn = np.where(elastic, kt * d1 * (c * dsn - s * dcn), -xi * mu * kn)
        r = kn * (two_r - (l1n - 2.0 * x * cn)) - kn * (two_r - x) * cn - tn * (1.0 + sn)
        dr = kn * (2.0 * cn + 2.0 * x * dcn) + kn * cn - kn * (two_r - x) * dcn \
            - dtn * (1.0 + sn) - tn * dsn
        step = np.where(bad, 0.0, -r / dr)
        if np.all(np.abs(step) <= 1e-13 * two_r):
            return x, tn, bad
        x = x + np.where(np.abs(step) <= 1e-13 * two_r, 0.0, step)
    raise RuntimeError("balance Newton did not converge")


def _hexagon(l1, l2, dl1, dl2, d1, s, c, t1, kn, kt, mu, two_r):
    n1 = kn * (two_r - d1)
    f2 = n1 * s - t1 * c  # eq. (9b)
    num = 2.0 * d1 * c * dl1 + 2.0 * d1 * s * dl2
    l1n, l2n = l1 + dl1, l2 + dl2
    # elastic trial: predictor from eq. (11) with A = 0, B = kt d1, then balance
    fp = (f2 - kt * d1 * (1.0 + s)) / kn
    x0 = d1 + (num - fp * dl2) / (2.0 * d1 * (c * c + 2.0) - 2.0 * s * fp)
    zero = np.zeros_like(d1)
    xe, te, bad_e = _balanced_d1(x0, l1n, l2n, d1, s, c, t1, kn, kt, mu, two_r, zero)
    slide = ~bad_e & (np.abs(te) > mu * kn * (two_r - xe))
    xi = np.where(slide, np.where(te >= 0.0, 1.0, -1.0), 0.0)
    # sliding: A = kn xi tan(phi_g), B = 0, on the cone
    fpp = f2 / kn
    x0p = d1 + (num - fpp * dl2) / (2.0 * d1 * (c * c + 2.0)
                                    + 2.0 * d1 * c * xi * mu * (1.0 + s) - 2.0 * s * fpp)
    xp, tp, bad_p = _balanced_d1(np.where(slide, x0p, xe), l1n, l2n, d1, s, c, t1, kn, kt, mu,
                                 two_r, xi)
    d1n = np.where(slide, xp, xe)
    t1n = np.where(slide, tp, te)
    bad = np.where(slide, bad_p, bad_e)
    sn, cn, _ = _end_geometry(d1n, l2n)
    return d1n, sn, cn, t1n, slide, bad


def _meso_stress(l1, d1, s, c, t1, kn, two_r):
    d2 = l1 - 2.0 * d1 * c
    n1, n2 = kn * (two_r - d1), kn * (two_r - d2)
    return (4.0 * n1 * d1 * c * c + 4.0 * t1 * d1 * c * s + 2.0 * n2 * d2,
            4.0 * n1 * d1 * s * s - 4.0 * t1 * d1 * c * s)  # eq. (17)


def numpy_update(deps, state0, rot, weights, kn, kt, mu, two_r, nsub=1, event_mode=True,
                 hexagon_wise=False, event_tol=1e-12):
    """One step of one point: returns ``(stress[6], state1[m])`` (tension-positive stress).

    Arguments as :func:`h3d_fenicsx.law.kernel.update_kernel` (normal projection only).
    """
    ec = -np.asarray(deps, dtype=np.float64)  # compression positive at the meso level
    state1 = state0.copy()
    nk = weights.shape[0]
    m = state1[_k.NX:_k.NX + _k.NFIELDS * nk].reshape(nk, _k.NFIELDS)
    stat = _k.status(state1.reshape(1, -1), nk)[0]
    st = stat.astype(np.int64)
    alive_a = (st & _k.BUCKLED_A) == 0
    alive_b = (st & _k.BUCKLED_B) == 0
    live = alive_a | alive_b
    st = np.where(live, st & ~(_k.SLIDE_A | _k.SLIDE_B), st)
    e = rot[:, :3, :] @ ec / nsub  # [K, 3] local normal strains per sub-step
    l1, l2, l3 = m[:, _k.L1].copy(), m[:, _k.L2].copy(), m[:, _k.L3].copy()
    d1, t1, d3, t3 = (m[:, i].copy() for i in (_k.D1, _k.T1, _k.D3, _k.T3))
    with np.errstate(invalid="ignore", divide="ignore"):  # dead fields may be anything
        sa, sb = 0.5 * l2 / d1, 0.5 * l3 / d3  # eq. (8) across n
        ca, cb = np.sqrt(1.0 - sa * sa), np.sqrt(1.0 - sb * sb)
    slide_a = np.zeros(len(st), bool)
    slide_b = np.zeros(len(st), bool)
    tol = -event_tol * two_r
    for _ in range(nsub):
        dl1, dl2, dl3 = -e[:, 0] * l1, -e[:, 1] * l2, -e[:, 2] * l3
        na = _hexagon(l1, l2, dl1, dl2, d1, sa, ca, t1, kn, kt, mu, two_r)
        nb = _hexagon(l1, l3, dl1, dl3, d3, sb, cb, t3, kn, kt, mu, two_r)
        d1, sa, ca, t1 = (np.where(alive_a, x, y) for x, y in zip(na[:4], (d1, sa, ca, t1),
                                                                    strict=True))
        d3, sb, cb, t3 = (np.where(alive_b, x, y) for x, y in zip(nb[:4], (d3, sb, cb, t3),
                                                                    strict=True))
        slide_a = np.where(alive_a, na[4], slide_a)
        slide_b = np.where(alive_b, nb[4], slide_b)
        l1 = np.where(live, l1 + dl1, l1)
        l2 = np.where(live, l2 + dl2, l2)
        l3 = np.where(live, l3 + dl3, l3)
        open_a = alive_a & (na[5] | (two_r - d1 < tol) | (two_r - (l1 - 2.0 * d1 * ca) < tol))
        open_b = alive_b & (nb[5] | (two_r - d3 < tol) | (two_r - (l1 - 2.0 * d3 * cb) < tol))
        if not hexagon_wise:
            anyo = open_a | open_b
            open_a, open_b = anyo & alive_a, anyo & alive_b
        if event_mode:
            st = st | np.where(open_a, _k.FLAG_A, 0) | np.where(open_b, _k.FLAG_B, 0)
        else:
            st = st | np.where(open_a, _k.BUCKLED_A, 0) | np.where(open_b, _k.BUCKLED_B, 0)
            alive_a &= ~open_a
            alive_b &= ~open_b
            live = alive_a | alive_b
    st = st | np.where(alive_a & slide_a, _k.SLIDE_A, 0) | np.where(alive_b & slide_b,
                                                                      _k.SLIDE_B, 0)
    for i, v in zip((_k.L1, _k.L2, _k.L3, _k.D1, _k.T1, _k.D3, _k.T3),
                    (l1, l2, l3, d1, t1, d3, t3), strict=True):
        m[:, i] = np.where(live, v, m[:, i])
    stat[:] = st
    a1, a2 = _meso_stress(l1, d1, sa, ca, t1, kn, two_r)
    b1, b3 = _meso_stress(l1, d3, sb, cb, t3, kn, two_r)
    loc = np.stack([np.where(alive_a, a1, 0.0) + np.where(alive_b, b1, 0.0),
                    np.where(alive_a, a2, 0.0), np.where(alive_b, b3, 0.0)], axis=1)
    sig = np.einsum("k,ki,kij->j", weights, loc, rot[:, :3, :])
    eps_v = state0[0] + ec[:3].sum()
    state1[0] = eps_v
    state1[1:7] = state0[1:7] + deps
    return -sig * np.exp(eps_v) / state0[_k.V0], state1
