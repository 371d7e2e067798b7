"""Material-point drivers for the prototype kernel :mod:`kernel_vol` (same folder).

* :func:`oedometer`: strain controlled, lateral strains zero, axial increments sized
  so that sigma_v changes by about 3 % per step; a K0 start from the stress-free state
  to 25 kPa (the model e0 chosen so that e there is the laboratory's), first loading
  to 400 kPa, unloading to 25 kPa; e read at 25 / 400 kPa by interpolation;
* :func:`drained`: drained triaxial compression at constant lateral stress p0 (secant
  on the lateral strain), from the laboratory e0 after isotropic consolidation;
* the step of either follows the package's event loop: step with the buckled set
  frozen, commit the flagged meso-structures and re-equilibrate at zero prescribed
  increment until none is left, then the renewal once, re-equilibrate, commit again.

Strains are logarithmic increments (as in the package kernel), compression positive;
e = (1 + e0) exp(-eps_v) - 1.
"""

from __future__ import annotations

import dataclasses
import math

import kernel_vol as kv
import numpy as np

from h3d_fenicsx.law.orientations import orientation_set
from h3d_fenicsx.law.parameters import H3DParameters, e0_to_alpha0, meso_volume

PARAMS_FILE = "h3d_fenicsx/data/karlsruhe-fine-sand.toml"

#: The mechanisms and the parameters each one switches on (``mp`` entries).
MECHS = {
    "off": (),
    "hertz": ("hz_ref", "hz_exp"),
    "compress": ("gam_v", "chi_v"),
    "cap": ("gam_v", "chi_v", "cap"),
    "compress_n": ("gam_v", "chi_v", "norm"),
    "rearr": ("gam_v", "den_m", "norm"),
    "rearr_cap": ("gam_v", "den_m", "norm", "cap"),
    "hertz+rearr": ("hz_ref", "hz_exp", "gam_v", "den_m", "norm"),
    "hertz+rearr+gradual": ("hz_ref", "hz_exp", "gam_v", "den_m", "norm", "rho"),
    "rearr+gradual": ("gam_v", "den_m", "norm", "rho"),
    "pren": ("cs_lam", "cs_ref"),
    "rearr+pren": ("gam_v", "den_m", "norm", "cs_lam", "cs_ref"),
    "rearr+pren+gradual": ("gam_v", "den_m", "norm", "cs_lam", "cs_ref", "rho"),
    "cap_n": ("gam_v", "chi_v", "cap", "norm"),
    "hertz+compress_n": ("hz_ref", "hz_exp", "gam_v", "chi_v", "norm"),
    "hertz+cap_n": ("hz_ref", "hz_exp", "gam_v", "chi_v", "cap", "norm"),
    "hertz+compress_n+gradual": ("hz_ref", "hz_exp", "gam_v", "chi_v", "norm", "rho"),
    "gradual": ("rho",),
    "hertz+compress": ("hz_ref", "hz_exp", "gam_v", "chi_v"),
    "hertz+compress+gradual": ("hz_ref", "hz_exp", "gam_v", "chi_v", "rho"),
    "hertz+cap": ("hz_ref", "hz_exp", "gam_v", "chi_v", "cap"),
    "cap+gradual": ("gam_v", "chi_v", "cap", "rho"),
    "hertz+cap+gradual": ("hz_ref", "hz_exp", "gam_v", "chi_v", "cap", "rho"),
}


@dataclasses.dataclass
class Law:
    """The prototype law: the shipped KFS parameters + one mechanism's parameters."""

    kn_over_r_g: float = 1.88948e8
    kt_over_kn: float = 0.892833
    phi_g: float = 29.3324
    gamma_t: float = 0.0363957
    chi: float = 1.0
    mech: str = "off"
    hz_ref: float = 0.0
    hz_exp: float = 0.0
    rho: float = 0.0
    gam_v: float = 0.0
    chi_v: float = 1.0
    den_m: float = 0.0
    cs_lam: float = 0.0
    cs_ref: float = 0.0  # <= 0: the mean overlap / 2 r_g at 100 kPa (isotropic, e 0.85)
    orientations: str = "axisym:16x16+sym"
    r_g: float = 3.0e-4

    @classmethod
    def shipped(cls, **kw):
        """The shipped ``karlsruhe-fine-sand.toml`` (its kn, kt/kn, phi_g, renewal)."""
        p = H3DParameters.from_toml(PARAMS_FILE)
        base = dict(kn_over_r_g=p.kn / p.r_g, kt_over_kn=p.kt_over_kn, phi_g=p.phi_g,
                    gamma_t=p.renewal_strain, chi=p.renewal_load, r_g=p.r_g)
        base.update(kw)
        return cls(**base)

    def build(self):
        if self.mech not in MECHS:
            raise ValueError(f"mech = {self.mech!r}: use one of {', '.join(MECHS)}")
        oset = orientation_set(self.orientations)
        if not oset.axisymmetric:
            raise ValueError(f"orientations = {self.orientations!r}: use an axisym: set")
        rot = oset.rotations
        self.n1sq = np.ascontiguousarray(rot[:, 0, 0] ** 2)
        self.t1sq = np.ascontiguousarray(rot[:, 1, 0] ** 2)
        self.w1sq = np.ascontiguousarray(rot[:, 2, 0] ** 2)
        self.weights = np.ascontiguousarray(oset.weights)
        self.kn = self.kn_over_r_g * self.r_g
        self.kt = self.kt_over_kn * self.kn
        self.mu = math.tan(math.radians(self.phi_g))
        self.two_r = 2.0 * self.r_g
        mp = np.zeros(kv.N_MP)
        on = MECHS[self.mech]
        if "hz_ref" in on:
            mp[kv.HZ_REF] = self.hz_ref
            mp[kv.HZ_EXP] = self.hz_exp
        if "rho" in on:
            mp[kv.RHO] = self.rho
        if "gam_v" in on:
            mp[kv.GAM_V] = self.gam_v
            # rearr: newcomers unloaded (chi_v = 0); the second parameter is den_m
            mp[kv.CHI_V] = self.chi_v if "chi_v" in on else 0.0
        if "cs_lam" in on:
            mp[kv.CS_LAM] = self.cs_lam
            mp[kv.CS_REF] = self.cs_ref if self.cs_ref > 0.0 else self._overlap_at(100e3)
        if "den_m" in on:
            mp[kv.DEN_M] = self.den_m
        mp[kv.CAP] = (1.0 if "cap" in on else 0.0) + (2.0 if "norm" in on else 0.0)
        self.mp = mp
        return self


    def _overlap_at(self, p):
        """Mean overlap / 2 r_g after isotropic compression to p (e0 0.85, mechanisms
        off): the reference of ``pren`` when cs_ref is not given (no shift at 100 kPa)."""
        off = dataclasses.replace(self, mech="off").build()
        pt = Point(off, 0.85)
        isotropic(pt, p)
        return kv.mean_overlap(pt.slots, off.two_r) / off.two_r


class DriverFailure(RuntimeError):
    pass


class Point:
    """One material point: state, trial step, commit, renewal."""

    def __init__(self, law: Law, e0_model: float):
        self.law = law
        self.e0 = e0_model
        alpha0 = e0_to_alpha0(e0_model)
        self.v0 = meso_volume(law.r_g, alpha0)  # eq. (18)
        self.slots, self.pt = kv.initial_state(law.weights, math.radians(alpha0), law.two_r)
        self.s1 = np.empty_like(self.slots)
        self.p1 = np.empty_like(self.pt)
        self.stress = (0.0, 0.0)
        self.events = 0

    def trial(self, a, b):
        L = self.law
        return kv.step(self.slots, self.pt, a, b, L.n1sq, L.t1sq, L.w1sq, L.kn, L.kt, L.mu,
                       L.two_r, self.v0, L.mp, self.s1, self.p1)

    def accept(self, sa, sr):
        self.slots, self.s1 = self.s1, self.slots
        self.pt, self.p1 = self.p1, self.pt
        self.stress = (sa, sr)

    def renew(self):
        L = self.law
        return kv.renew(self.slots, self.pt, self.e0, L.gamma_t, L.chi, L.two_r, L.n1sq,
                        L.weights, L.mp)

    @property
    def e(self):
        return (1.0 + self.e0) * math.exp(-self.pt[kv.EV]) - 1.0

    def buckled(self):
        st = self.slots[:, kv.ST].astype(int)
        alive = (st & kv.BUCKLED_A) == 0
        return 1.0 - float(np.sum(self.slots[alive, kv.W]))

    def settle(self, rest, max_rounds=60):
        """The package's event loop after a step: commit + re-equilibrate (``rest()``
        solves the zero-increment step and accepts it) until no event is pending, then
        the renewal, re-equilibrate, commit again."""
        n = 0
        for _ in range(max_rounds):
            nb = kv.commit(self.slots)
            if nb == 0:
                break
            n += nb
            rest()
        else:
            raise DriverFailure("event loop did not settle")
        if self.renew():
            rest()
            for _ in range(max_rounds):
                nb = kv.commit(self.slots)
                if nb == 0:
                    break
                n += nb
                rest()
        self.events = n
        return n


# -- oedometer (strain controlled) ----------------------------------------------------------

def _oed_step(pt: Point, a):
    sa, sr, _ = pt.trial(a, 0.0)
    pt.accept(sa, sr)

    def rest():
        s, r, _ = pt.trial(0.0, 0.0)
        pt.accept(s, r)

    pt.settle(rest)
    return pt.stress


def _oed_branch(pt: Point, target, rec, up=True, d_rel=0.03, da_max=2e-4, da_min=1e-7,
                max_steps=20000):
    """Axial steps until sigma_v crosses ``target`` (up or down); records (sv, sh, e)."""
    sv = pt.stress[0]
    m = None
    for _ in range(max_steps):
        if (up and sv >= target) or (not up and sv <= target):
            return
        if m is None or not m > 0.0:
            da = 1e-5
        else:
            da = d_rel * max(sv, 5e3) / m
        da = min(max(da, da_min), da_max)
        if not up:
            da = -da
        sv_old = sv
        sv, sh = _oed_step(pt, da)
        rec.append((sv, sh, pt.e, pt.pt[kv.EA]))
        m = (sv - sv_old) / da
        if not math.isfinite(sv):
            raise DriverFailure("non-finite stress")
    raise DriverFailure("oedometer branch did not reach its target")


def _cross(rec, i0, target, up):
    """Void ratio where sigma_v first crosses ``target`` after record i0 (interpolated)."""
    for i in range(max(i0, 1), len(rec)):
        s0, s1 = rec[i - 1][0], rec[i][0]
        if (up and s0 < target <= s1) or (not up and s0 > target >= s1):
            t = (target - s0) / (s1 - s0)
            return rec[i - 1][2] + t * (rec[i][2] - rec[i - 1][2])
    return math.nan


def oedometer_once(law: Law, e0_model, s_lo=25e3, s_hi=400e3):
    pt = Point(law, e0_model)
    rec = [(0.0, 0.0, pt.e, 0.0)]
    _oed_branch(pt, s_lo, rec)
    i_lo = len(rec) - 1
    e_lo = _cross(rec, 1, s_lo, True)
    _oed_branch(pt, s_hi, rec)
    e_hi = _cross(rec, i_lo, s_hi, True)
    i_hi = len(rec) - 1
    _oed_branch(pt, s_lo, rec, up=False)
    e_back = _cross(rec, i_hi, s_lo, False)
    return dict(e_lo=e_lo, e_hi=e_hi, e_back=e_back, curve=np.array(rec), i_lo=i_lo,
                i_hi=i_hi, e0_model=e0_model)


def oedometer(law: Law, e_lab25, s_lo=25e3, s_hi=400e3, iters=4):
    """Oedometric test from the laboratory void ratio at 25 kPa: returns dict with
    de_load (25 -> 400), recovered fraction (400 -> 25), curve [sv, sh, e, eps_a]."""
    e0m = e_lab25
    for _ in range(iters):
        r = oedometer_once(law, e0m, s_lo, s_lo * 1.0001)
        e0m = (1.0 + e_lab25) * (1.0 + e0m) / (1.0 + r["e_lo"]) - 1.0
    r = oedometer_once(law, e0m, s_lo, s_hi)
    r["de_load"] = r["e_lo"] - r["e_hi"]
    r["recovered"] = (r["e_back"] - r["e_hi"]) / r["de_load"]
    return r


# -- drained triaxial -------------------------------------------------------------------

def _solve_lateral(pt: Point, a, target, b0, tol):
    """Root b of sigma_r(a, b) = target (secant with a bracket, bisection fallback)."""
    def f(b):
        sa, sr, nf = pt.trial(a, b)
        return sr - target, sa, sr

    scale = max(abs(a), 1e-4)
    x0 = b0
    f0 = f(x0)
    x1 = b0 - 0.5 * scale if f0[0] > 0 else b0 + 0.5 * scale
    f1 = f(x1)
    lo = hi = None
    for x, fx in ((x0, f0), (x1, f1)):
        if fx[0] < 0:
            lo = x if lo is None or x > lo else lo
        else:
            hi = x if hi is None or x < hi else hi
    for _ in range(100):
        if abs(f1[0]) <= tol:
            return x1, f1
        x2 = x1 - f1[0] * (x1 - x0) / (f1[0] - f0[0]) if f1[0] != f0[0] else x1 + scale
        if lo is not None and hi is not None and not (lo < x2 < hi):
            x2 = 0.5 * (lo + hi)
        elif lo is None and not x2 > x1 - 20 * scale:
            x2 = x1 - 20 * scale
        elif hi is None and not x2 < x1 + 20 * scale:
            x2 = x1 + 20 * scale
        x0, f0 = x1, f1
        x1, f1 = x2, f(x2)
        if not math.isfinite(f1[0]):
            raise DriverFailure("non-finite stress in the lateral solve")
        if f1[0] < 0:
            lo = x1 if lo is None or x1 > lo else lo
        else:
            hi = x1 if hi is None or x1 < hi else hi
    if abs(f1[0]) <= 1e3 * tol:
        return x1, f1
    raise DriverFailure("lateral stress could not be held")


def isotropic(pt: Point, p0, nsteps=20):
    """Isotropic compression from the stress-free state to p0 (a = b; p imposed)."""
    for i in range(1, nsteps + 1):
        target = p0 * i / nsteps

        def g(x, target=target):
            sa, sr, nf = pt.trial(x, x)
            return (sa + 2 * sr) / 3 - target, sa, sr
        x0, x1 = 0.0, 1e-5
        g0, g1 = g(x0), g(x1)
        for _ in range(80):
            if abs(g1[0]) < 1e-10 * p0:
                break
            x2 = x1 - g1[0] * (x1 - x0) / (g1[0] - g0[0])
            x0, g0 = x1, g1
            x1, g1 = x2, g(x2)
        pt.accept(g1[1], g1[2])

        def rest(target=target):
            s, r, _ = pt.trial(0.0, 0.0)
            pt.accept(s, r)
        pt.settle(rest)


def e0_model_for(law: Law, e0_lab, p0):
    """Model e0 whose void ratio after isotropic compression to p0 is ``e0_lab``."""
    e0m = e0_lab
    for _ in range(4):
        pt = Point(law, e0m)
        isotropic(pt, p0)
        e0m = (1.0 + e0_lab) * math.exp(pt.pt[kv.EV]) - 1.0
    return e0m


def drained(law: Law, e0_lab, p0, eps_max=0.40, da=1e-3, da_first=2e-4, eps_fine=0.02):
    """Drained triaxial compression (sigma_r = p0) from e0_lab after consolidation.

    Returns arrays eps_a, q, p, e, eps_v (from the start of shear, contraction +),
    buckled, events; 'failed' (the lateral stress could not be held)."""
    e0m = e0_model_for(law, e0_lab, p0)
    pt = Point(law, e0m)
    isotropic(pt, p0)
    ev0, ea0 = pt.pt[kv.EV], pt.pt[kv.EA]
    tol = 1e-9 * p0
    out = {k: [] for k in ("eps_a", "q", "p", "e", "eps_v", "buckled", "events")}
    b_prev = 0.0
    failed = False

    def rest():
        _, res = _solve_lateral(pt, 0.0, p0, 0.0, tol)
        pt.accept(res[1], res[2])

    try:
        while pt.pt[kv.EA] - ea0 < eps_max - 1e-12:
            a = da_first if pt.pt[kv.EA] - ea0 < eps_fine - 1e-12 else da
            b, res = _solve_lateral(pt, a, p0, b_prev, tol)
            pt.accept(res[1], res[2])
            b_prev = b
            pt.settle(rest)
            sa, sr = pt.stress
            out["eps_a"].append(pt.pt[kv.EA] - ea0)
            out["q"].append(sa - sr)
            out["p"].append((sa + 2 * sr) / 3)
            out["e"].append(pt.e)
            out["eps_v"].append(pt.pt[kv.EV] - ev0)
            out["buckled"].append(pt.buckled())
            out["events"].append(pt.events)
    except DriverFailure:
        failed = True
    res = {k: np.array(v) for k, v in out.items()}
    res["failed"] = failed
    res["e0_model"] = e0m
    return res


def max_drop(eps_a, q, window=1e-3):
    """Largest fall of q over any axial-strain window of ``window`` as % of q before it."""
    best = 0.0
    j = 0
    n = len(q)
    for i in range(n):
        while j < n and eps_a[j] - eps_a[i] <= window + 1e-12:
            j += 1
        if q[i] <= 0:
            continue
        seg = q[i:j]
        best = max(best, 100.0 * (q[i] - seg.min()) / q[i])
    return best


def undrained(law: Law, e0_lab, p0, eps_max=0.20, da=1e-3, da_first=2e-4, eps_fine=0.02):
    """Undrained (constant volume: b = -a / 2) triaxial compression from e0_lab after
    isotropic consolidation to p0; the events and the renewal at fixed strain."""
    e0m = e0_model_for(law, e0_lab, p0)
    pt = Point(law, e0m)
    isotropic(pt, p0)
    ea0 = pt.pt[kv.EA]
    out = {k: [] for k in ("eps_a", "q", "p")}

    def rest():
        s, r, _ = pt.trial(0.0, 0.0)
        pt.accept(s, r)

    while pt.pt[kv.EA] - ea0 < eps_max - 1e-12:
        a = da_first if pt.pt[kv.EA] - ea0 < eps_fine - 1e-12 else da
        sa, sr, _ = pt.trial(a, -0.5 * a)
        pt.accept(sa, sr)
        pt.settle(rest)
        sa, sr = pt.stress
        out["eps_a"].append(pt.pt[kv.EA] - ea0)
        out["q"].append(sa - sr)
        out["p"].append((sa + 2 * sr) / 3)
        if out["p"][-1] < 1e-3 * p0:
            break
    return {k: np.array(v) for k, v in out.items()}
