"""Material-point drivers for the prototype of :mod:`kernel_cs` (drained / undrained triaxial).

Why not the package's drivers: they expect events to lower the stress and a consistent
tangent; re-formation makes the stress jump upwards. This driver needs neither:

* drained (constant lateral stress sigma_r = p0): the axial strain increment ``a`` is
  imposed; the lateral increment ``b`` is the root of ``sigma_r(b) - p0`` found by a
  secant iteration (bracketed, bisection fallback) with the buckled set frozen (event
  mode); then the events are committed (:func:`kernel_cs.commit`: buckling and
  re-formation) and the lateral stress restored at zero axial increment (``a = 0``,
  solve for ``b`` again), repeated until no event is left (at most ``max_rounds``);
* undrained (constant volume): ``b = -a / 2``; events are committed at fixed strain;
* isotropic compression from the stress-free state to p0 (``a = b``, p0 in 20 steps).

Strains are logarithmic increments (as in the package kernel); void ratio
``e = (1 + e0) exp(-eps_v) - 1``.
"""

from __future__ import annotations

import dataclasses
import math

import kernel_cs as kc
import numpy as np

from h3d_fenicsx.law.orientations import orientation_set
from h3d_fenicsx.law.parameters import e0_to_alpha0


@dataclasses.dataclass
class Law:
    """Parameters of the prototype law (published 3D-H + one renewal mechanism)."""

    kn_over_r_g: float = 8.23e8  # Pa (the published law's best fit on KFS)
    kt_over_kn: float = 0.77
    phi_g: float = 33.13  # deg
    mech: str = "none"
    p1: float = 0.0
    p2: float = 0.0
    orientations: str = "axisym:16x16+sym"
    r_g: float = 1.0e-3

    def build(self):
        oset = orientation_set(self.orientations)
        rot = oset.rotations
        self.n1sq = np.ascontiguousarray(rot[:, 0, 0] ** 2)
        self.t1sq = np.ascontiguousarray(rot[:, 1, 0] ** 2)
        self.w1sq = np.ascontiguousarray(rot[:, 2, 0] ** 2)
        self.weights = np.ascontiguousarray(oset.weights)
        self.kn = self.kn_over_r_g * self.r_g
        self.kt = self.kt_over_kn * self.kn
        self.mu = math.tan(math.radians(self.phi_g))
        self.two_r = 2.0 * self.r_g
        self.mech_id = kc.MECH_NAMES[self.mech]
        return self


class Point:
    """One material point: state, trial step, commit."""

    def __init__(self, law: Law, e0_model: float):
        self.law = law
        self.e0 = e0_model
        a0 = math.radians(e0_to_alpha0(e0_model))
        r = law.r_g
        self.v0 = 32.0 * r ** 3 * math.sin(a0) ** 2 * (math.cos(a0) / 3.0 + 0.5)  # eq. (18)
        self.slots, self.pt = kc.initial_state(law.weights, a0, law.two_r)
        self.s1 = np.empty_like(self.slots)
        self.p1 = np.empty_like(self.pt)
        self.stress = (0.0, 0.0)

    def trial(self, a, b):
        L = self.law
        return kc.step(self.slots, self.pt, a, b, L.n1sq, L.t1sq, L.w1sq, L.weights, L.kn, L.kt,
                       L.mu, L.two_r, self.v0, self.e0, L.mech_id, L.p1, L.p2, self.s1, self.p1)

    def accept(self, sa, sr):
        self.slots, self.s1 = self.s1, self.slots
        self.pt, self.p1 = self.p1, self.pt
        self.stress = (sa, sr)

    def commit_events(self):
        L = self.law
        return kc.commit(self.slots, self.pt, self.e0, L.two_r, L.mech_id, L.p1, L.p2)

    @property
    def e(self):
        return (1.0 + self.e0) * math.exp(-self.pt[kc.EV]) - 1.0

    def fractions(self):
        st = self.slots[:, kc.ST].astype(int)
        buck = float(np.sum(self.law.weights[(st & kc.BUCKLED_A) != 0]))
        return buck, float(self.pt[kc.POOL])


def _solve_lateral(pt: Point, a, target, b0, tol):
    """Root b of sigma_r(a, b) = target (secant with a bracket, bisection fallback)."""
    def f(b):
        sa, sr, nf = pt.trial(a, b)
        return sr - target, sa, sr, nf

    scale = max(abs(a), 1e-4)
    x0 = b0
    f0 = f(x0)
    x1 = b0 - 0.5 * scale if f0[0] > 0 else b0 + 0.5 * scale  # sigma_r grows with b
    f1 = f(x1)
    lo = hi = None
    for x, fx in ((x0, f0), (x1, f1)):
        if fx[0] < 0:
            lo = x if lo is None or x > lo else lo
        else:
            hi = x if hi is None or x < hi else hi
    for _ in range(80):
        if abs(f1[0]) <= tol:
            return x1, f1
        if f1[0] != f0[0]:
            x2 = x1 - f1[0] * (x1 - x0) / (f1[0] - f0[0])
        else:
            x2 = x1 + scale
        if lo is not None and hi is not None and not (lo < x2 < hi):
            x2 = 0.5 * (lo + hi)
        elif lo is None and not x2 > x1 - 20 * scale:
            x2 = x1 - 20 * scale
        elif hi is None and not x2 < x1 + 20 * scale:
            x2 = x1 + 20 * scale
        x0, f0 = x1, f1
        x1, f1 = x2, f(x2)
        if f1[0] < 0:
            lo = x1 if lo is None or x1 > lo else lo
        else:
            hi = x1 if hi is None or x1 < hi else hi
    return x1, f1 if abs(f1[0]) <= 1e3 * tol else None


def isotropic(pt: Point, p0, nsteps=20):
    """Isotropic compression from the stress-free state to p0 (a = b, p imposed)."""
    for i in range(1, nsteps + 1):
        target = p0 * i / nsteps
        # mean stress is monotonic in a = b: secant on a
        def g(x, target=target):
            sa, sr, nf = pt.trial(x, x)
            return (sa + 2 * sr) / 3 - target, sa, sr
        x0, x1 = 0.0, 1e-5
        g0, g1 = g(x0), g(x1)
        for _ in range(60):
            if abs(g1[0]) < 1e-10 * p0:
                break
            x2 = x1 - g1[0] * (x1 - x0) / (g1[0] - g0[0])
            x0, g0 = x1, g1
            x1, g1 = x2, g(x2)
        pt.accept(g1[1], g1[2])
        pt.commit_events()


def e0_model_for(law: Law, e0_lab, p0):
    """Model e0 (stress-free state) whose void ratio after isotropic compression to p0
    is ``e0_lab`` (fixed-point iteration; the compaction is about p0 / (kn / r_g))."""
    e0m = e0_lab
    for _ in range(4):
        pt = Point(law, e0m)
        isotropic(pt, p0)
        e0m = (1.0 + e0_lab) * math.exp(pt.pt[kc.EV]) - 1.0
    return e0m


def drained_from_model_e0(law: Law, e0_model, p0, eps_max, da, max_rounds=30):
    """Drained triaxial compression from the model's stress-free e0 (no root find), at
    uniform increments ``da``: rows (eps_a from the start of shear, q/p, e), one per
    increment. What the package's ``isotropic_then_drained`` does, for comparisons."""
    pt = Point(law, e0_model)
    isotropic(pt, p0)
    ea0, b, out = pt.pt[kc.EA], 0.0, []
    while pt.pt[kc.EA] - ea0 < eps_max - 1e-12:
        b, res = _solve_lateral(pt, da, p0, b, 1e-9 * p0)
        pt.accept(res[1], res[2])
        for _ in range(max_rounds):
            if sum(pt.commit_events()) == 0:
                break
            _, res = _solve_lateral(pt, 0.0, p0, 0.0, 1e-9 * p0)
            pt.accept(res[1], res[2])
        sa, sr = pt.stress
        out.append((pt.pt[kc.EA] - ea0, (sa - sr) / ((sa + 2 * sr) / 3), pt.e))
    return np.array(out)


def drained(law: Law, e0_lab, p0, eps_max=0.40, da=1e-3, da_first=2e-4, eps_fine=0.02,
            max_rounds=30, record_every=1):
    """Drained triaxial compression (sigma_r = p0) from e0_lab (after consolidation).

    Returns a dict of arrays: eps_a, q, p, e, eps_v (from the start of shear, contraction
    +), buckled, pool, events; and 'failed' (True if the lateral stress could not be
    held: collapse)."""
    e0m = e0_model_for(law, e0_lab, p0)
    pt = Point(law, e0m)
    isotropic(pt, p0)
    ev0 = pt.pt[kc.EV]
    ea0 = pt.pt[kc.EA]
    tol = 1e-9 * p0
    out = {k: [] for k in ("eps_a", "q", "p", "e", "eps_v", "buckled", "pool", "events")}
    b_prev = 0.0
    failed = False
    n = 0
    while pt.pt[kc.EA] - ea0 < eps_max - 1e-12:
        a = da_first if pt.pt[kc.EA] - ea0 < eps_fine else da
        b, res = _solve_lateral(pt, a, p0, b_prev, tol)
        if res is None:
            failed = True
            break
        pt.accept(res[1], res[2])
        b_prev = b
        nev = 0
        for _ in range(max_rounds):
            nb, nr = pt.commit_events()
            nev += nb + nr
            if nb + nr == 0:
                break
            _, res = _solve_lateral(pt, 0.0, p0, 0.0, tol)
            if res is None:
                failed = True
                break
            pt.accept(res[1], res[2])
        if failed:
            break
        n += 1
        sa, sr = pt.stress
        if n % record_every == 0:
            out["eps_a"].append(pt.pt[kc.EA] - ea0)
            out["q"].append(sa - sr)
            out["p"].append((sa + 2 * sr) / 3)
            out["e"].append(pt.e)
            out["eps_v"].append(pt.pt[kc.EV] - ev0)
            bk, pool = pt.fractions()
            out["buckled"].append(bk)
            out["pool"].append(pool)
            out["events"].append(nev)
    res = {k: np.array(v) for k, v in out.items()}
    res["failed"] = failed
    res["e0_model"] = e0m
    return res


def undrained(law: Law, e0_lab, p0, eps_max=0.40, da=1e-3, da_first=2e-4, eps_fine=0.02,
              p_liq=10e3):
    """Undrained (constant volume) triaxial compression; stops as liquefied if p < p_liq."""
    e0m = e0_model_for(law, e0_lab, p0)
    pt = Point(law, e0m)
    isotropic(pt, p0)
    ea0 = pt.pt[kc.EA]
    out = {k: [] for k in ("eps_a", "q", "p", "e")}
    liquefied = False
    while pt.pt[kc.EA] - ea0 < eps_max - 1e-12:
        a = da_first if pt.pt[kc.EA] - ea0 < eps_fine else da
        sa, sr, _ = pt.trial(a, -0.5 * a)
        pt.accept(sa, sr)
        for _ in range(30):
            nb, nr = pt.commit_events()
            if nb + nr == 0:
                break
            sa, sr, _ = pt.trial(0.0, 0.0)
            pt.accept(sa, sr)
        p = (sa + 2 * sr) / 3
        out["eps_a"].append(pt.pt[kc.EA] - ea0)
        out["q"].append(sa - sr)
        out["p"].append(p)
        out["e"].append(pt.e)
        if p < p_liq:
            liquefied = True
            break
    res = {k: np.array(v) for k, v in out.items()}
    res["liquefied"] = liquefied
    return res
