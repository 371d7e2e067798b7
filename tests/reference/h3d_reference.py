"""An independent reference of the 3D-H material point with the renewal ``turnover``.

README. A test helper, not part of the package: a second implementation of one material
point of the 3D-H law (Xiong, Nicot & Yin 2017) and of the renewal ``turnover``, written
from the equations, against which ``tests/test_renewal.py`` checks the package. It
imports nothing from ``h3d_fenicsx``: it takes rotations and weights of an orientation
set (the tests pass ``orientation_set(name).rotations`` / ``.weights``, the public API)
and plain numbers (kn, kt, tan(phi_g), r_g, e0, gamma_t, chi); NumPy and SciPy do the
rest. It is slow and simple on purpose (NumPy over the hexagons, SciPy root finders,
no tangent): use small orientation sets.

What it implements (equation numbers of the paper; conventions and corrections of
H3D-NOTES; everything compression positive):

* a meso-structure: two hexagons A (n, t) and B (n, w) sharing l1; per hexagon the
  distance d of contact 1 (3), the opening angle alpha and the tangential force T of
  contact 1; contact 2 (4) from compatibility (8), ``d2 = l1 - 2 d1 cos(alpha)``, and
  ``l2 = 2 d1 sin(alpha)``; normal forces from the contact law (A2), ``N = kn (2 r - d)``;
* kinematic localisation by the normal projection (H3D-NOTES §4):
  ``dl_i = -(p_i . de . p_i) l_i``, p_i the rows n, t, w of the rotation, with the
  current l_i;
* one increment of a hexagon: the end-of-increment d1 solves the balance row (9c) with
  the correction G2 = T1 (H3D-NOTES §2), ``N2 = N1 cos(alpha) + T1 (1 + sin(alpha))``,
  exactly (scipy.optimize: vectorised secant, bracketing fallback), with the contact law
  (A1)/(A2) applied directly: elastic trial ``T1 = T1_0 + kt d1_0 (alpha - alpha_0)``;
  if ``|T1| > tan(phi_g) N1`` the contact slides, ``T1 = xi tan(phi_g) N1`` (xi the sign
  of the trial), and (9c) is solved again;
* the meso-stress (17), the average (16) over the set with its (per-point) weights,
  divided by ``V_m = V_d12(alpha0) J`` (18), J the volume ratio; the void ratio
  ``e = (1 + e0) J - 1`` and e0 <-> alpha0 by (20);
* buckling (H3D-NOTES §4, meso-structure-wise, in events): a meso-structure whose
  contact would open (``2 r - d < -1e-12 2 r`` for any of its four contacts, or no
  solution of (9c) with ``sin(alpha) < 1``) is flagged during an increment, then after
  it buckled for good (no force, no update) and the lateral stress restored at zero
  axial increment, until no flag is left;
* the renewal ``turnover`` once per committed load step, after its events (definition:
  the package's report ``demos/report/critical_state.md``, "The mechanism", and the
  prototype's M4 in ``prototypes/critical_state/README.md``, here applied after the
  step): the drive is the strain since the last renewal, its deviator ``dev``,
  ``deq = sqrt(2/3 dev : dev)``, ``g_k = n_k . dev . n_k``; the pool ``P = 1 - sum of
  the living weights`` is regained by ``P min(1, deq / gamma_t)`` shared over the
  orientations with ``g_k > 0`` in proportion to ``w0_k g_k``; a buckled orientation is
  reborn as a fresh hexagon pair F(alpha(e), chi delta_bar) with its share as weight; in
  a living one a fraction ``f = dw / (w + dw) + deq / gamma_t`` (at most 1) is replaced
  by fresh hexagons F(alpha(e), its own overlaps): l1, l2, l3, T1, T3 mixed linearly, d1,
  d3 kept, the angles from (8); then the lateral stress is restored and the events that
  brings are committed;
* the volumetric mechanism ``rearrangement`` (with ``turnover``; definition: the
  package's report ``demos/report/volumetric.md`` and the prototype of
  ``prototypes/volumetric/README.md``): (b) in the renewal, a further fraction
  ``f_v = min(1, <tr de>_+ / (gamma_v delta_bar / 2 r) ((e - e_45) / (1 - e_45))^(2/3))``
  (at most 1 - f) of every living population is replaced by unloaded fresh hexagons
  F(alpha, 0), d1 and d3 mixed too; (d) the fresh hexagons of every renewal are formed at
  alpha(e + lambda ln(max(delta_bar, delta_ref / 4) / delta_ref)), delta_ref = 2 r
  100 kPa r / kn; (c) in the
  stress (16) each living weight is multiplied by S(x) = 3x^2 - 2x^3 (clipped to [0, 1]),
  x = (smallest overlap of the four contacts) / (0.3 delta_r), delta_r the mean overlap
  stored at the last renewal (no factor before the first), and a flagged one weighs 0;
* drivers: isotropic compression to p0 in equal stress increments (strain a = b), and
  drained compression (axial increment imposed, the two lateral strains equal and their
  mean stress held at p0 by a bracketed root find), the two drivers the package's
  ``isotropic_then_drained`` runs with ``DriverOptions(axisymmetric=True)``.

Not implemented: the tangent, sub-steps (one increment per step), the literal
localisation, hexagon-wise buckling, cut-backs of a step.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from scipy import optimize

#: A contact is open when its overlap is below -OPEN_TOL * 2 r (the band of H3D-NOTES §4:
#: an exactly touching contact, as in the stress-free state, does not open).
OPEN_TOL = 1e-12
#: (9c) is solved until the correction of d1 is below this times 2 r.
X_TOL = 1e-15


# -- geometry: eqs. (18), (20) -----------------------------------------------------------

def void_ratio_of_alpha(alpha: float) -> float:
    """Eq. (20): the void ratio of a meso-structure of opening angle ``alpha`` (rad)."""
    c = math.cos(alpha)
    return (-4.0 * c ** 3 - 6.0 * c ** 2 + 4.0 * c + 6.0) / math.pi - 1.0


#: Domain of alpha where (20) is a bijection: 45 deg (grains 2, 7, 10 touch) to the
#: maximum of e (d e / d cos = 0: 12 c^2 + 12 c - 4 = 0).
ALPHA_MIN = math.radians(45.0)
ALPHA_MAX = math.acos((-1.0 + math.sqrt(1.0 + 4.0 / 3.0)) / 2.0)


def alpha_of_void_ratio(e: float) -> float:
    """Eq. (20) inverted (rad), clamped to [ALPHA_MIN, ALPHA_MAX]."""
    lo, hi = void_ratio_of_alpha(ALPHA_MIN), void_ratio_of_alpha(ALPHA_MAX)
    if e <= lo:
        return ALPHA_MIN
    if e >= hi:
        return ALPHA_MAX
    return optimize.brentq(lambda a: void_ratio_of_alpha(a) - e, ALPHA_MIN, ALPHA_MAX,
                           xtol=1e-15, rtol=1e-15)


def meso_volume(alpha0: float, r_g: float) -> float:
    """Eq. (18): V_d12 = 32 r^3 sin^2(alpha0) (cos(alpha0) / 3 + 1 / 2)."""
    return 32.0 * r_g ** 3 * math.sin(alpha0) ** 2 * (math.cos(alpha0) / 3.0 + 0.5)


def fresh_hexagon(alpha: float, overlap, two_r: float):
    """A fresh hexagon: contact 1 with ``overlap``, T1 = 0; (9c) with T1 = 0 gives
    N2 = N1 cos(alpha), so contact 2 has the overlap ``overlap cos(alpha)``; the branch
    lengths from (8). Returns (l_n, l_perp, d1)."""
    d1 = two_r - overlap
    d2 = two_r - overlap * math.cos(alpha)
    return d2 + 2.0 * d1 * math.cos(alpha), 2.0 * d1 * math.sin(alpha), d1


# -- the law ---------------------------------------------------------------------------

@dataclass(frozen=True)
class Law:
    """Parameters of the reference: contact law (A1), grain size, initial state, set."""

    kn: float  #: normal contact stiffness (N/m)
    kt: float  #: tangential contact stiffness (N/m)
    phi_g: float  #: friction angle of the contacts (deg)
    r_g: float  #: grain radius (m)
    e0: float  #: void ratio of the stress-free state
    rotations: np.ndarray  #: [K, 3, 3], rows n, t, w
    weights: np.ndarray  #: [K], summing to 1
    axisymmetric: bool = False  #: an ``axisym`` set (one theta; average over theta)
    renewal: bool = False  #: the renewal ``turnover``
    gamma_t: float = 0.04  #: renewal_strain
    chi: float = 1.0  #: renewal_load
    rearrangement: bool = False  #: the volumetric mechanism ``rearrangement``
    gamma_v: float = 3.5  #: rearrangement_strain
    lam: float = 0.0  #: critical_state_slope

    @property
    def mu(self) -> float:
        return math.tan(math.radians(self.phi_g))

    @property
    def two_r(self) -> float:
        return 2.0 * self.r_g

    @cached_property
    def alpha0(self) -> float:
        if not void_ratio_of_alpha(ALPHA_MIN) <= self.e0 <= void_ratio_of_alpha(ALPHA_MAX):
            raise ValueError(f"e0 = {self.e0} is outside the domain of eq. (20)")
        return alpha_of_void_ratio(self.e0)

    @cached_property
    def v0(self) -> float:
        """V_d12(alpha0), eq. (18)."""
        return meso_volume(self.alpha0, self.r_g)


@dataclass
class Point:
    """The state of one material point (compression positive).

    Per meso-structure k: ``branch[k]`` = (l1, l2, l3); per hexagon (column 0: A, 1: B):
    ``d[k, h]`` (d1 or d3), ``alpha[k, h]``, ``T[k, h]``; ``buckled[k]``, ``flagged[k]``
    (would open: committed by :func:`commit_events`); ``w[k]`` the weights. Per point:
    ``strain`` (3x3, the sum of the increments), ``eps_v`` (its trace) and ``ref`` (the
    strain at the last renewal)."""

    branch: np.ndarray
    d: np.ndarray
    alpha: np.ndarray
    T: np.ndarray
    buckled: np.ndarray
    flagged: np.ndarray
    w: np.ndarray
    strain: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    ref: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    overlap_r: float = 0.0  #: mean overlap at the last renewal (``rearrangement``)

    @property
    def eps_v(self) -> float:
        return float(np.trace(self.strain))

    def copy(self) -> Point:
        return Point(*(np.array(getattr(self, f)) for f in (
            "branch", "d", "alpha", "T", "buckled", "flagged", "w", "strain", "ref")),
            overlap_r=self.overlap_r)


def initial_point(law: Law) -> Point:
    """Stress-free meso-structures at alpha0: d = 2 r, T = 0 (H3D-NOTES §4)."""
    k = law.weights.shape[0]
    ln, lp, d1 = fresh_hexagon(law.alpha0, 0.0, law.two_r)
    return Point(branch=np.tile([ln, lp, lp], (k, 1)), d=np.full((k, 2), d1),
                 alpha=np.full((k, 2), law.alpha0), T=np.zeros((k, 2)),
                 buckled=np.zeros(k, bool), flagged=np.zeros(k, bool),
                 w=np.array(law.weights, dtype=float))


def void_ratio(law: Law, pt: Point) -> float:
    """e = (1 + e0) J - 1, J = exp(-eps_v) (H3D-NOTES §3)."""
    return (1.0 + law.e0) * math.exp(-pt.eps_v) - 1.0


# -- one increment of the hexagons: (8), (9c), (A2) ------------------------------------

def _residual(x, ln, lp, d0, alpha0, t0, xi, law: Law):
    """(9c) with G2 = T1 at the end of the increment, as a function of x = d1 there.

    ``xi`` = 0: elastic (T1 = T1_0 + kt d1_0 (alpha - alpha_0)); +-1: sliding."""
    s = np.minimum(0.5 * lp / x, 1.0)
    c = np.sqrt(1.0 - s * s)
    n1 = law.kn * (law.two_r - x)
    n2 = law.kn * (law.two_r - (ln - 2.0 * x * c))
    t1 = np.where(xi == 0.0, t0 + law.kt * d0 * (np.arcsin(s) - alpha0), xi * law.mu * n1)
    return n2 - n1 * c - t1 * (1.0 + s)


def _solve_9c(ln, lp, d0, alpha0, t0, xi, law: Law):
    """End-of-increment d1 of every hexagon: vectorised secant (scipy), then a bracketed
    Brent solve for any hexagon where the secant did not converge. NaN: no solution with
    sin(alpha) < 1 (the hexagon cannot close: it opens)."""
    args = (ln, lp, d0, alpha0, t0, xi, law)
    with warnings.catch_warnings():  # the hexagons it misses are solved again below
        warnings.simplefilter("ignore", RuntimeWarning)
        x = optimize.newton(_residual, d0.copy(), x1=d0 + 1e-7 * law.two_r, args=args,
                            tol=X_TOL * law.two_r, maxiter=100, full_output=True)[0]
        x = np.array(x, dtype=float)
        ok = np.isfinite(x) & (x > 0.5 * lp)  # sin(alpha) < 1
        r = np.where(ok, _residual(np.where(ok, x, d0), *args), np.inf)
    for i in np.flatnonzero(~(np.abs(r) < 1e-10 * law.kn * law.two_r)):
        x[i] = _brent_one(tuple(a[i:i + 1] for a in args[:-1]), law)
    return x


def _brent_one(args, law: Law) -> float:
    """(9c) for one hexagon (arrays of length 1), bracketed from its start value."""
    def f(x):
        return float(_residual(np.array([x]), *args, law)[0])

    x_min = 0.5 * float(args[1][0]) * (1.0 + 1e-14)  # sin(alpha) < 1
    h, x0 = 1e-6 * law.two_r, max(float(args[2][0]), x_min)
    for _ in range(60):
        a, b = max(x0 - h, x_min), x0 + h
        if f(a) * f(b) <= 0.0:
            return optimize.brentq(f, a, b, xtol=X_TOL * law.two_r, rtol=1e-15)
        h *= 2.0
    return math.nan


def hexagon_increment(ln, lp, dln, dlp, d0, alpha0, t0, law: Law):
    """One increment of hexagons (arrays): start state (branch lengths ``ln`` along n and
    ``lp`` across, d1, alpha, T1) and branch increments. Returns (d1, alpha, T1, sliding,
    no_solution) at the end: elastic trial, Coulomb check, plastic re-solve (A2)."""
    ln1, lp1 = ln + dln, lp + dlp
    zero = np.zeros_like(d0)
    x = _solve_9c(ln1, lp1, d0, alpha0, t0, zero, law)
    s = np.minimum(0.5 * lp1 / x, 1.0)
    t = t0 + law.kt * d0 * (np.arcsin(s) - alpha0)
    sliding = np.abs(t) > law.mu * law.kn * (law.two_r - x)
    if sliding.any():
        xi = np.where(sliding, np.sign(t), 0.0)
        xs = _solve_9c(ln1[sliding], lp1[sliding], d0[sliding], alpha0[sliding], t0[sliding],
                       xi[sliding], law)
        x = x.copy()
        x[sliding] = xs
        s = np.minimum(0.5 * lp1 / x, 1.0)
        t = np.where(sliding, xi * law.mu * law.kn * (law.two_r - x), t)
    bad = ~np.isfinite(x)
    x = np.where(bad, d0, x)
    alpha = np.where(bad, alpha0, np.arcsin(np.minimum(0.5 * lp1 / x, 1.0)))
    return x, alpha, np.where(bad, t0, t), sliding & ~bad, bad


def hexagon_stress(ln, d1, alpha, t1, law: Law):
    """Meso-stress (17) of hexagons: (contribution to sigma_nn, sigma_tt or sigma_ww)."""
    s, c = np.sin(alpha), np.cos(alpha)
    d2 = ln - 2.0 * d1 * c
    n1 = law.kn * (law.two_r - d1)
    n2 = law.kn * (law.two_r - d2)
    nn = 4.0 * n1 * d1 * c * c + 4.0 * t1 * d1 * c * s + 2.0 * n2 * d2
    tt = 4.0 * n1 * d1 * s * s - 4.0 * t1 * d1 * c * s
    return nn, tt


def overlaps_open(ln, d1, alpha, two_r: float):
    """Whether contact 1 or contact 2 of each hexagon has opened (beyond the band)."""
    d2 = ln - 2.0 * d1 * np.cos(alpha)
    band = -OPEN_TOL * two_r
    return (two_r - d1 < band) | (two_r - d2 < band)


# -- the material point ----------------------------------------------------------------

def stress(law: Law, pt: Point) -> np.ndarray:
    """Macro stress (3x3, compression +): eq. (16) with eq. (17), over V_m = V0 J."""
    live = ~pt.buckled
    nn, tt = hexagon_stress(pt.branch[:, [0, 0]], pt.d, pt.alpha, pt.T, law)
    local = np.stack([nn.sum(axis=1), tt[:, 0], tt[:, 1]], axis=1)  # sigma_nn, tt, ww
    w = pt.w
    if law.rearrangement and pt.overlap_r > 0.0:  # gradual buckling
        d2 = pt.branch[:, [0, 0]] - 2.0 * pt.d * np.cos(pt.alpha)
        smallest = np.minimum((law.two_r - pt.d).min(axis=1), (law.two_r - d2).min(axis=1))
        x = np.clip(smallest / (0.3 * pt.overlap_r), 0.0, 1.0)
        w = np.where(pt.flagged, 0.0, w * x * x * (3.0 - 2.0 * x))
    local = np.where(live[:, None], local, 0.0) * w[:, None]
    p = law.rotations
    sig = np.einsum("ki,kia,kib->ab", local, p, p)
    if law.axisymmetric:  # the ring of copies about x1: lateral mean, no shear
        lat = 0.5 * (sig[1, 1] + sig[2, 2])
        sig = np.diag([sig[0, 0], lat, lat])
    return sig * math.exp(pt.eps_v) / law.v0


def trial(law: Law, pt: Point, de: np.ndarray) -> Point:
    """One increment ``de`` (3x3, compression +) from the committed ``pt``, the buckled
    set frozen: the meso-structures that open are only flagged (event mode)."""
    out = pt.copy()
    live = np.flatnonzero(~pt.buckled)
    p = law.rotations[live]
    e_loc = np.einsum("kia,ab,kib->ki", p, de, p)  # p_i . de . p_i
    l0 = pt.branch[live]
    dl = -e_loc * l0  # normal projection: contraction shortens the branches
    ln = np.repeat(l0[:, :1], 2, axis=1).ravel()
    dln = np.repeat(dl[:, :1], 2, axis=1).ravel()
    lp, dlp = l0[:, 1:].ravel(), dl[:, 1:].ravel()
    d, a, t, _, bad = hexagon_increment(ln, lp, dln, dlp, pt.d[live].ravel(),
                                        pt.alpha[live].ravel(), pt.T[live].ravel(), law)
    shape = (live.size, 2)
    out.branch[live] = l0 + dl
    out.d[live], out.alpha[live], out.T[live] = d.reshape(shape), a.reshape(shape), \
        t.reshape(shape)
    opened = overlaps_open(out.branch[live][:, [0, 0]], out.d[live], out.alpha[live], law.two_r)
    out.flagged[live] |= opened.any(axis=1) | bad.reshape(shape).any(axis=1)
    out.strain = pt.strain + de
    return out


def commit_events(pt: Point) -> int:
    """Buckle the flagged meso-structures for good (meso buckling: both hexagons)."""
    n = int(pt.flagged.sum())
    pt.buckled |= pt.flagged
    pt.flagged[:] = False
    return n


def renew(law: Law, pt: Point) -> bool:
    """The renewal ``turnover`` in place (module docstring); True if it acted."""
    de = pt.strain - pt.ref
    pt.ref = pt.strain.copy()
    dev = de - np.trace(de) / 3.0 * np.eye(3)
    deq = math.sqrt(2.0 / 3.0 * float(np.sum(dev * dev)))
    if not deq > 1e-10 * abs(np.trace(de) / 3.0):
        deq = 0.0  # isotropic (to round-off): nothing regained
    live = ~pt.buckled
    living = pt.w[live].sum()
    overlap = law.two_r - pt.d  # contacts 1 and 3
    dbar = float((pt.w[live, None] * overlap[live]).sum() / (2.0 * living)) if living > 0 else 0.0
    e = void_ratio(law, pt)
    fv = 0.0
    if law.rearrangement and np.trace(de) > 0.0 and dbar > 0.0:
        e45 = void_ratio_of_alpha(math.radians(45.0))
        free = max((e - e45) / (1.0 - e45), 0.0)
        fv = min(1.0, float(np.trace(de)) * law.two_r / (law.gamma_v * dbar) * free ** (2 / 3))
    if deq == 0.0 and fv == 0.0:
        if law.rearrangement:
            pt.overlap_r = dbar
        return False  # nothing renewed
    if law.rearrangement:
        ref = law.two_r * 100e3 * law.r_g / law.kn
        e += law.lam * math.log(max(dbar, 0.25 * ref) / ref)
    alpha = alpha_of_void_ratio(e)
    n = law.rotations[:, 0, :]
    g = np.einsum("ka,ab,kb->k", n, dev, n)
    pool = max(1.0 - living, 0.0)
    gpos = np.where(g > 0.0, g, 0.0)
    gsum = float(law.weights @ gpos)
    gain = pool * min(1.0, deq / law.gamma_t) if gsum > 0.0 else 0.0
    dw = gain * law.weights * gpos / gsum if gain > 0.0 else np.zeros_like(g)
    # rebirths of buckled orientations
    born = pt.buckled & (dw > 0.0)
    ln, lp, d1 = fresh_hexagon(alpha, law.chi * dbar, law.two_r)
    pt.branch[born] = [ln, lp, lp]
    pt.d[born], pt.alpha[born], pt.T[born] = d1, alpha, 0.0
    pt.w[born] = dw[born]
    pt.buckled[born] = False
    # turnover of the living ones (their own overlaps)
    f = np.minimum(1.0, dw[live] / (pt.w[live] + dw[live]) + deq / law.gamma_t)[:, None]
    fl = fresh_hexagon(alpha, overlap[live], law.two_r)  # arrays [n_live, 2]
    l_old = pt.branch[live]
    l_new = np.column_stack([fl[0].mean(axis=1), fl[1][:, 0], fl[1][:, 1]])
    fr = np.minimum(fv, 1.0 - f)  # rearrangement: unloaded fresh hexagons
    lu, pu, du = fresh_hexagon(alpha, 0.0, law.two_r)
    pt.branch[live] = (1.0 - f - fr) * l_old + f * l_new + fr * np.array([lu, pu, pu])
    d = (1.0 - fr) * pt.d[live] + fr * du
    pt.d[live] = d
    pt.alpha[live] = np.arcsin(np.minimum(0.5 * pt.branch[live][:, 1:] / d, 0.999999))
    pt.T[live] = (1.0 - f - fr) * pt.T[live]
    pt.w[live] = pt.w[live] + dw[live]
    if law.rearrangement:
        live = ~pt.buckled
        pt.overlap_r = float((pt.w[live, None] * (law.two_r - pt.d[live])).sum()
                             / (2.0 * pt.w[live].sum()))
    return True


# -- drivers ---------------------------------------------------------------------------

def _axial(a: float, b: float) -> np.ndarray:
    return np.diag([a, b, b])


def _root(fun, guess: float, h: float) -> float:
    """The root of an increasing ``fun`` near ``guess`` (bracket grown from ``h``)."""
    lo, hi = guess - h, guess + h
    flo, fhi = fun(lo), fun(hi)
    for _ in range(60):
        if flo <= 0.0 <= fhi:
            return optimize.brentq(fun, lo, hi, xtol=1e-18, rtol=1e-15, maxiter=200)
        h *= 2.0
        if flo > 0.0:
            hi, fhi = lo, flo
            lo = guess - h
            flo = fun(lo)
        else:
            lo, flo = hi, fhi
            hi = guess + h
            fhi = fun(hi)
    raise RuntimeError("no bracket for the stress condition")


def _restore_lateral(law: Law, pt: Point, p0: float) -> Point:
    """The lateral stress back at p0 at zero axial increment (after events)."""
    b = _root(lambda x: lateral(stress(law, trial(law, pt, _axial(0.0, x)))) - p0, 0.0, 1e-6)
    return trial(law, pt, _axial(0.0, b))


def lateral(sig: np.ndarray) -> float:
    return 0.5 * (sig[1, 1] + sig[2, 2])


def _events_then_renewal(law: Law, pt: Point, restore) -> tuple[Point, int]:
    """The event loop after a committed step: commit, restore, until no flag is left;
    then the renewal once (restore, and events again). Returns (point, events)."""
    events = 0
    for renewal_done in (False, True):
        while pt.flagged.any():
            events += commit_events(pt)
            pt = restore(pt)
        if renewal_done or not (law.renewal and renew(law, pt)):
            break
        pt = restore(pt)
    return pt, events


def isotropic(law: Law, p0: float, n_steps: int = 20) -> tuple[Point, list[float]]:
    """Isotropic compression from the stress-free state to p0 in ``n_steps`` equal
    increments of the mean stress (a = b). Returns (point, e after each step)."""
    pt, es = initial_point(law), []

    def mean(pt):
        return float(np.trace(stress(law, pt))) / 3.0

    for i in range(1, n_steps + 1):
        target = p0 * i / n_steps
        a = _root(lambda x, q=pt, t=target: mean(trial(law, q, x * np.eye(3))) - t, 0.0, 1e-6)
        pt = trial(law, pt, a * np.eye(3))

        def restore(q, target=target):
            x = _root(lambda y: mean(trial(law, q, y * np.eye(3))) - target, 0.0, 1e-7)
            return trial(law, q, x * np.eye(3))

        pt, _ = _events_then_renewal(law, pt, restore)
        es.append(void_ratio(law, pt))
    return pt, es


def drained(law: Law, pt: Point, p0: float, eps_max: float,
            d_eps: float) -> tuple[np.ndarray, Point]:
    """Drained compression from ``pt`` at lateral stress p0, axial increments ``d_eps``.

    Returns rows (eps_a from the start, q/p, e, events), one per increment, and the
    point at the end."""
    rows, b = [], 0.0
    n = int(round(eps_max / d_eps))

    def restore(q):
        return _restore_lateral(law, q, p0)

    for i in range(1, n + 1):
        b = _root(lambda x, q=pt: lateral(stress(law, trial(law, q, _axial(d_eps, x)))) - p0, b,
                  0.25 * d_eps)
        pt = trial(law, pt, _axial(d_eps, b))
        pt, events = _events_then_renewal(law, pt, restore)
        sig = stress(law, pt)
        p = float(np.trace(sig)) / 3.0
        rows.append((i * d_eps, (sig[0, 0] - lateral(sig)) / p, void_ratio(law, pt), events))
    return np.array(rows), pt
