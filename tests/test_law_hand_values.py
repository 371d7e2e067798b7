"""The 3D-H law against values derived by hand, for one meso-structure at a time.

Everything expected here is computed in this file from the paper's equations
(Xiong, Nicot & Yin 2017) and the conventions of H3D-NOTES, never by the package:

* geometry of the 10-grain cluster: compatibility eq. (8), the hull volume eq. (18)
  (a prism and two pyramids, H3D-NOTES §3);
* contact law eq. (A2) ``N = kn (2 r_g - d)``, balance row (9c) with ``G2 = T1``
  (H3D-NOTES §2): ``N2 = N1 cos(alpha) + T1 (1 + sin(alpha))``; tangential force of a
  step ``T1' = T1 + kt d1 sin(alpha' - alpha)`` (eq. 10 with ``B = kt d1``, ``d1`` and
  ``alpha`` at the start of the step, the rotation measured by its sine: the kernel's
  documented reading of eq. 10 for a finite step), Coulomb cone ``|T1| <= tan(phi_g) N1``,
  on the cone ``T1 = xi tan(phi_g) N1`` with ``xi`` the sign of the elastic trial;
* meso-stress eq. (17) as the Love-Weber sum ``sum_c f^c (x) b^c`` over the 12 contacts
  of the cluster, built from grain positions and contact forces (eqs. 9a, 9b fix the
  direction of T1), not by retyping eq. (17);
* macro stress eq. (16) for one orientation: ``sigma = P^T sigma_meso P / V_m`` with
  ``V_m = V_d12(alpha0) J``, ``J = exp(sum of the volumetric increments)``
  (H3D-NOTES §3-4), tension positive on the FE side (meso level compression positive);
* kinematic localisation eq. (6): literal ``dl = (P deps P^T) l`` or the normal
  projection ``dl_i = (P deps P^T)_ii l_i`` (H3D-NOTES §4; deps tension positive, i.e.
  ``dl = -(P eps_c P^T) l`` with the compression-positive strain of the meso level).

Elastic steps are built backwards ("inverse design"): the end state of the step is
chosen (d1', alpha1' of hexagon A, alpha2' of hexagon B), the balance row then gives
the rest in closed form, and the strain increment that produces it follows from the
localisation. Steps that slide or open contacts need the forward problem: there the
balance row is solved by bisection on d1' (a scalar, bracketing, written here).
"""

import math

import numpy as np
import pytest

from h3d_fenicsx.law import layout as K
from h3d_fenicsx.law.h3d import H3DMaterial
from h3d_fenicsx.law.orientations import OrientationSet
from h3d_fenicsx.law.parameters import H3DParameters

SQ2 = math.sqrt(2.0)
ALPHA0 = math.radians(50.0)
C0, S0 = math.cos(ALPHA0), math.sin(ALPHA0)
#: e0 of alpha0 = 50 deg by eq. (20), so that alpha0 is an input of the hand values.
E0 = (-4.0 * C0**3 - 6.0 * C0**2 + 4.0 * C0 + 6.0) / math.pi - 1.0
PAR = H3DParameters(kn=1.5e5, kt_over_kn=0.5, phi_g=27.0, e0=E0, r_g=3.0e-4)
KN, KT, R = 1.5e5, 0.75e5, 3.0e-4
TR = 2.0 * R
MU = math.tan(math.radians(27.0))
#: Hull of the 10 initial centres (d = 2 r_g, alpha0): a prism of rhombic section
#: (diagonals l2 = l3 = 2 d sin(alpha0)) and length d2 = 2 r_g, plus two pyramids of
#: height d cos(alpha0) on it: V = (l2 l3 / 2) (d2 + 2/3 d cos(alpha0)), eq. (18).
V0 = 0.5 * (2.0 * TR * S0) ** 2 * (TR + 2.0 / 3.0 * TR * C0)


# -- frames, Mandel vectors ------------------------------------------------------------
def rot_x(a):
    """Rotation about x1, eq. (4)."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a):
    """Rotation about x2 as printed in eq. (4)."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])


#: The frames used: rows n, t, w of P = Rx(psi) Ry(phi) Rx(theta) (eq. 4).
FRAMES = {
    "identity": np.eye(3),
    "turned": rot_x(-0.6) @ rot_y(1.0) @ rot_x(0.4),
}


def to_mandel(t):
    """Mandel vector (xx, yy, zz, sqrt2 yz, sqrt2 xz, sqrt2 xy) of a symmetric tensor."""
    return np.array([t[0, 0], t[1, 1], t[2, 2], SQ2 * t[1, 2], SQ2 * t[0, 2], SQ2 * t[0, 1]])


def from_mandel(v):
    """Symmetric tensor of a Mandel vector (inverse of :func:`to_mandel`)."""
    a, b, c = v[5] / SQ2, v[4] / SQ2, v[3] / SQ2
    return np.array([[v[0], a, b], [a, v[1], c], [b, c, v[2]]])


# -- the material and its state ----------------------------------------------------------
def one_meso(frame, params=PAR, **kw):
    """A material point holding ONE meso-structure with local frame ``FRAMES[frame]``."""
    oset = OrientationSet(f"one:{frame}", FRAMES[frame][None], np.array([1.0]))
    return H3DMaterial(params, oset, n_substeps=1, **kw)


def make_state(br, hex_a, hex_b, eps_v=0.0, strain=None, status=0, params=PAR):
    """State of one point with one meso-structure (layout: :mod:`h3d_fenicsx.law.layout`).

    ``hex_a = (d1, alpha1, T1)``, ``hex_b = (d3, alpha2, T3)``, branch vector
    ``br = (l1, l2, l3)``. The angles are not stored: the kernel reads them from eq. (8),
    sin(alpha1) = l2 / (2 d1), so ``br`` must agree with them.
    """
    s = np.zeros((1, K.state_size(1, False)))
    s[0, 0] = eps_v
    s[0, K.E0], s[0, K.V0] = params.e0, params.meso_volume0
    if strain is not None:
        s[0, 1:7] = strain
    m = s[0, K.NX:K.NX + K.NFIELDS]
    m[[K.L1, K.L2, K.L3]] = br
    for (d, a, t), (i_d, i_t), lt in ((hex_a, (K.D1, K.T1), br[1]), (hex_b, (K.D3, K.T3), br[2])):
        assert math.isclose(lt, 2.0 * d * math.sin(a), rel_tol=1e-12), "br and alpha disagree"
        m[[i_d, i_t]] = d, t
    K.status(s, 1)[0, 0] = status
    return s


def read_state(s):
    """``(br, (d1, alpha1, T1), (d3, alpha2, T3), status)`` of a one-meso state."""
    m = s[0, K.NX:K.NX + K.NFIELDS]
    br = m[[K.L1, K.L2, K.L3]]
    ha = (m[K.D1], math.asin(0.5 * m[K.L2] / m[K.D1]), m[K.T1])
    hb = (m[K.D3], math.asin(0.5 * m[K.L3] / m[K.D3]), m[K.T3])
    return br, ha, hb, int(K.status(s, 1)[0, 0])


def run(mat, s0, deps, tangent=False):
    """One ``update`` of one point: ``(stress[6], tangent[6, 6] or None, state1)``."""
    stress = np.zeros((1, 6))
    tg = np.zeros((1, 6, 6)) if tangent else None
    s1 = np.empty_like(s0)
    mat.update(np.ascontiguousarray(deps, dtype=float)[None], s0, stress, tg, s1)
    return stress[0], (tg[0] if tangent else None), s1


# -- hand model: geometry and balance ------------------------------------------------------
def other_diagonal(d, alpha, t):
    """``d2`` of a hexagon in balance: (9c) with G2 = T1 and N = kn (2 r_g - d), eq. (A2)."""
    n1 = KN * (TR - d)
    n2 = n1 * math.cos(alpha) + t * (1.0 + math.sin(alpha))
    return TR - n2 / KN


def balanced_branch(d, alpha, t):
    """``(l1, l_transverse)`` of a hexagon in balance, eq. (8)."""
    return other_diagonal(d, alpha, t) + 2.0 * d * math.cos(alpha), 2.0 * d * math.sin(alpha)


def d_for_l1(l1, alpha, t=0.0, tau=None):
    """``d`` of a hexagon in balance with a given ``l1`` and opening angle (closed form).

    From eq. (8) and (9c): ``l1 = 2 r_g (1 - c) + 3 d c - T (1 + s) / kn``; with a given
    ``T`` this is linear in ``d``; with ``T = tau tan(phi_g) kn (2 r_g - d)`` too.
    """
    c, s = math.cos(alpha), math.sin(alpha)
    if tau is None:
        return (l1 - TR * (1.0 - c) + t * (1.0 + s) / KN) / (3.0 * c)
    return (l1 - TR * (1.0 - c) + tau * MU * TR * (1.0 + s)) / (3.0 * c + tau * MU * (1.0 + s))


def hexagon_step(l1n, ln, d, alpha, t):
    """Forward hand solve of one hexagon over one step: ``(d', alpha', T', xi)``.

    The unknown is d' (= x); sin(alpha') = l'/(2 x) (eq. 8), d2' = l1' - 2 x cos(alpha');
    the residual of (9c) is bisected on a bracket of +-1 % around d. Elastic trial first,
    then the Coulomb check and, if violated, the cone ``T' = xi tan(phi_g) kn (2 r_g - x)``.
    """
    s0, c0 = math.sin(alpha), math.cos(alpha)

    def tangential(x, xi):
        sn = 0.5 * ln / x
        if xi == 0.0:  # sin(alpha' - alpha) = s' c - c' s
            return t + KT * d * (sn * c0 - math.sqrt(1.0 - sn * sn) * s0)
        return xi * MU * KN * (TR - x)

    def residual(x, xi):
        sn = 0.5 * ln / x
        cn = math.sqrt(1.0 - sn * sn)
        n1 = KN * (TR - x)
        n2 = KN * (TR - (l1n - 2.0 * x * cn))
        return n2 - n1 * cn - tangential(x, xi) * (1.0 + sn)

    def bisect(xi):
        lo, hi = 0.99 * d, 1.01 * d
        flo = residual(lo, xi)
        assert flo * residual(hi, xi) < 0.0, "no sign change of the balance row"
        while True:
            mid = 0.5 * (lo + hi)
            if mid in (lo, hi):
                return mid
            fm = residual(mid, xi)
            if (fm < 0.0) == (flo < 0.0):
                lo, flo = mid, fm
            else:
                hi = mid

    xi = 0.0
    x = bisect(xi)
    tn = tangential(x, xi)
    if abs(tn) > MU * KN * (TR - x):
        xi = 1.0 if tn >= 0.0 else -1.0
        x = bisect(xi)
        tn = tangential(x, xi)
    return x, math.asin(0.5 * ln / x), tn, xi


def localise(br, frame, deps, literal):
    """Branch vector after one step, eq. (6): literal or normal projection."""
    p = FRAMES[frame]
    e = p @ from_mandel(deps) @ p.T  # local strain, tension positive
    return br + (e @ br if literal else np.diag(e) * br)


# -- hand model: stress ----------------------------------------------------------------------
def hexagon_love_weber(l1, d, alpha, t, axis):
    """Love-Weber sum ``sum_c f^c (x) b^c`` over the 6 contacts of one hexagon (eq. 17).

    Local frame (n, t, w) = (e0, e1, e2); the hexagon lies in the (n, e_axis) plane.
    Grains 1 and 4 at -+ l1/2 on n (shared by both hexagons), grain 2 at
    ``x1 + d (cos n + sin a)``; contact 1 (grains 1-2): the force on grain 2 is
    ``N1 u + T1 v`` with ``u = cos n + sin a`` and ``v = sin n - cos a`` (eqs. 9a, 9b:
    its components along n and a are F1a and F2). The load is symmetric (paper §3.2):
    the other three contacts of length d are the mirror images of contact 1 in the planes
    normal to n and to a; contacts 2 (grains 2-3 and 2'-3') are normal, along n.
    """
    n, a = np.eye(3)[0], np.eye(3)[axis]
    c, s = math.cos(alpha), math.sin(alpha)
    g1, g4 = -0.5 * l1 * n, 0.5 * l1 * n
    n1 = KN * (TR - d)
    u, v = c * n + s * a, s * n - c * a
    contacts = []  # (from grain position, to grain position, force on the second)
    for mn in (1.0, -1.0):
        for ma in (1.0, -1.0):
            mirror = np.eye(3) - (1.0 - mn) * np.outer(n, n) - (1.0 - ma) * np.outer(a, a)
            start = g1 if mn > 0 else g4
            contacts.append((start, start + d * (mirror @ u), mirror @ (n1 * u + t * v)))
    for ma in (1.0, -1.0):  # contact 2: grain 2 (2') to grain 3 (3'), mirror images in n
        g2 = contacts[0 if ma > 0 else 1][1]
        g3 = contacts[2 if ma > 0 else 3][1]
        b = g3 - g2
        d2 = np.linalg.norm(b)
        contacts.append((g2, g3, KN * (TR - d2) * b / d2))
    sig = np.zeros((3, 3))
    for x_from, x_to, f in contacts:
        sig += np.outer(f, x_to - x_from)
    return sig


def hand_stress(frame, l1, hex_a, hex_b, eps_v, alive=(True, True)):
    """Macro stress (Mandel, tension positive) of one meso-structure, eqs. (16)-(17)."""
    sig = np.zeros((3, 3))
    if alive[0]:
        sig += hexagon_love_weber(l1, *hex_a, axis=1)
    if alive[1]:
        sig += hexagon_love_weber(l1, *hex_b, axis=2)
    p = FRAMES[frame]
    vm = V0 * math.exp(-eps_v)  # eps_v compression positive: J = exp(-eps_v)
    return to_mandel(-(p.T @ sig @ p) / vm)


def virgin():
    """The stress-free initial meso-structure (H3D-NOTES §4): br, hexagons, eps_v."""
    br = np.array([TR * (1.0 + 2.0 * C0), 2.0 * TR * S0, 2.0 * TR * S0])
    return br, (TR, ALPHA0, 0.0), (TR, ALPHA0, 0.0), 0.0


def prestressed():
    """A hand-built balanced meso-structure, loaded and with tangential forces."""
    d1, a1 = TR * (1.0 - 4e-4), math.radians(51.0)
    t1 = 0.3 * MU * KN * (TR - d1)
    l1, l2 = balanced_branch(d1, a1, t1)
    a2, tau = math.radians(50.5), -0.2
    d3 = d_for_l1(l1, a2, tau=tau)
    t3 = tau * MU * KN * (TR - d3)
    return np.array([l1, l2, 2.0 * d3 * math.sin(a2)]), (d1, a1, t1), (d3, a2, t3), 0.02


START = {"virgin": virgin, "prestressed": prestressed}


def test_hand_model_is_consistent():
    """Checks of the hand model itself (so that the other tests compare with sense).

    The Love-Weber sum is diagonal in (n, t, w) (paper §3.3) and equals eq. (17) as
    printed, the start states are balanced, and for d = 2 r_g, alpha0 the
    prism-and-pyramids volume equals eq. (18) as printed.
    """
    eq18 = 32.0 * R**3 * S0**2 * (C0 / 3.0 + 0.5)
    assert V0 == pytest.approx(eq18, rel=1e-14)
    assert PAR.alpha0 == pytest.approx(50.0, abs=1e-12)
    br, ha, hb, _ = prestressed()
    sig = hexagon_love_weber(br[0], *ha, axis=1) + hexagon_love_weber(br[0], *hb, axis=2)
    assert np.abs(sig - np.diag(np.diag(sig))).max() < 1e-14 * np.abs(sig).max()
    # eq. (17) as printed, with N_i = kn (2 r_g - d_i) and d2, d4 from eq. (8)
    (d1, a1, t1), (d3, a2, t3) = ha, hb
    d2, d4 = br[0] - 2 * d1 * math.cos(a1), br[0] - 2 * d3 * math.cos(a2)
    n1, n2, n3, n4 = (KN * (TR - d) for d in (d1, d2, d3, d4))
    c1, s1, c2, s2 = math.cos(a1), math.sin(a1), math.cos(a2), math.sin(a2)
    eq17 = [4 * n1 * d1 * c1**2 + 4 * t1 * d1 * c1 * s1 + 2 * n2 * d2
            + 4 * n3 * d3 * c2**2 + 4 * t3 * d3 * c2 * s2 + 2 * n4 * d4,
            4 * n1 * d1 * s1**2 - 4 * t1 * d1 * c1 * s1,
            4 * n3 * d3 * s2**2 - 4 * t3 * d3 * c2 * s2]
    np.testing.assert_allclose(np.diag(sig), eq17, rtol=1e-13)
    for (d, a, t), lt in ((ha, br[1]), (hb, br[2])):
        assert 2.0 * d * math.sin(a) == pytest.approx(lt, rel=1e-15)
        d2 = br[0] - 2.0 * d * math.cos(a)
        n1, n2 = KN * (TR - d), KN * (TR - d2)
        assert n2 - n1 * math.cos(a) - t * (1.0 + math.sin(a)) == pytest.approx(
            0.0, abs=1e-12 * n1)
        assert abs(t) < MU * n1 and n2 > 0.0
        # the forward solve of a zero step returns the start
        x, _, _, xi = hexagon_step(br[0], lt, d, a, t)
        assert xi == 0.0 and x == pytest.approx(d, rel=1e-15)


# -- eqs. (16)-(17) on a hand-built state -------------------------------------------------
@pytest.mark.parametrize("frame", ["identity", "turned"])
@pytest.mark.parametrize("status", [0, K.BUCKLED_A, K.BUCKLED_B])
def test_stress_of_a_hand_built_state(frame, status):
    # any state (here not balanced) carries the Love-Weber stress of its live hexagons,
    # divided by V_m = V_d12(alpha0) exp(-eps_v)
    mat = one_meso(frame, PAR.with_overrides(buckling="hexagon"))
    ha = (TR * (1.0 - 3e-4), math.radians(52.0), 4e-3)
    hb = (TR * (1.0 - 1e-4), math.radians(47.0), -2e-3)
    br = np.array([TR * 2.3, 2.0 * ha[0] * math.sin(ha[1]), 2.0 * hb[0] * math.sin(hb[1])])
    s = make_state(br, ha, hb, eps_v=0.05, status=status)
    got = mat.stress_of(s)[0]
    alive = ((status & K.BUCKLED_A) == 0, (status & K.BUCKLED_B) == 0)
    want = hand_stress(frame, br[0], ha, hb, 0.05, alive)
    # only round-off: sums of a few products of O(1) relative accuracy
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-13 * np.abs(want).max())


# -- elastic steps, inverse design --------------------------------------------------------
#: Local shear of the designed steps (tension positive, tensor components nt, nw, tw).
SHEAR = (4e-5, -3e-5, 2e-5)


def design_step(start, frame, literal):
    """An elastic step and its exact result, built backwards from the end state.

    Hexagon A ends at d1' = d1 + 2 r_g 5e-5 (virgin: 3e-4 overlap) with alpha1' = alpha1
    + 3e-5; its T1' follows from the contact law, N2' from (9c), d2' from (A2) and l1',
    l2' from (8). Hexagon B ends at alpha2' = alpha2 - 2e-5 with the same l1', which fixes
    d3' in closed form (:func:`d_for_l1`). The local strain E that maps l to l' is
    ``E_ii = l_i'/l_i - 1`` (normal projection; its shear SHEAR must be ignored) or, for
    the literal eq. (6), the symmetric E with ``E l = l' - l`` and shear SHEAR. The global
    increment is ``P^T E P``.

    Returns ``(state0, deps, expected)``, ``expected = (l', hex_a', hex_b', eps_v')``.
    """
    br, (d1, a1, t1), (d3, a2, t3), eps_v = START[start]()
    d1n = TR * (1.0 - 3e-4) if start == "virgin" else d1 + TR * 5e-5
    a1n = a1 + 3e-5
    t1n = t1 + KT * d1 * math.sin(a1n - a1)
    l1n, l2n = balanced_branch(d1n, a1n, t1n)
    a2n = a2 - 2e-5
    t3n = t3 + KT * d3 * math.sin(a2n - a2)
    d3n = d_for_l1(l1n, a2n, t=t3n)
    ln = np.array([l1n, l2n, 2.0 * d3n * math.sin(a2n)])
    for d, t in ((d1n, t1n), (d3n, t3n)):  # elastic: inside the cone, contacts closed
        assert abs(t) < 0.5 * MU * KN * (TR - d) and TR - d > 2e-4 * TR
    dl = ln - br
    ent, enw, etw = SHEAR
    if literal:
        diag = [(dl[0] - ent * br[1] - enw * br[2]) / br[0],
                (dl[1] - ent * br[0] - etw * br[2]) / br[1],
                (dl[2] - enw * br[0] - etw * br[1]) / br[2]]
    else:
        diag = dl / br
    e_loc = np.array([[diag[0], ent, enw], [ent, diag[1], etw], [enw, etw, diag[2]]])
    p = FRAMES[frame]
    deps = to_mandel(p.T @ e_loc @ p)
    s0 = make_state(br, (d1, a1, t1), (d3, a2, t3), eps_v=eps_v,
                    strain=np.array([1e-3, -2e-3, 0.0, 1e-4, 0.0, 0.0]))
    eps_vn = eps_v - np.trace(e_loc)  # compression positive
    return s0, deps, (ln, (d1n, a1n, t1n), (d3n, a2n, t3n), eps_vn)


CASES = [("normal", False), ("normal", True), ("literal", True)]


@pytest.mark.parametrize("start", ["virgin", "prestressed"])
@pytest.mark.parametrize("frame", ["identity", "turned"])
@pytest.mark.parametrize("localisation, general", CASES)
def test_elastic_step_state_and_stress(start, frame, localisation, general):
    mat = one_meso(frame, PAR.with_overrides(localisation=localisation))
    mat._general_kernel = general
    s0, deps, (ln, ha, hb, eps_v) = design_step(start, frame, localisation == "literal")
    stress, _, s1 = run(mat, s0, deps)
    br, ha_k, hb_k, st = read_state(s1)
    # branch vector: l + (-e) l in the kernel, from a deps whose round-off is ~1e-16 of
    # its size (1e-4): l is exact to a few ulps
    np.testing.assert_allclose(br, ln, rtol=1e-14, atol=0)
    assert st == 0  # elastic, nothing flagged
    for got, want in ((ha_k, ha), (hb_k, hb)):
        # overlaps >= 2e-4 2 r_g; Newton stops below 1e-14 2 r_g (BALANCE_TOL), so the
        # overlaps, angles and forces are exact to < 1e-10 relative
        assert TR - got[0] == pytest.approx(TR - want[0], rel=1e-10)
        assert got[1] == pytest.approx(want[1], rel=0, abs=1e-12)
        assert got[2] == pytest.approx(want[2], rel=0, abs=1e-10 * KN * (TR - want[0]))
    assert s1[0, 0] == pytest.approx(eps_v, rel=0, abs=1e-17)
    np.testing.assert_allclose(s1[0, 1:7], s0[0, 1:7] + deps, rtol=0, atol=1e-19)
    want = hand_stress(frame, ln[0], ha, hb, eps_v)
    # forces exact to < 1e-10 (above), the rest is round-off
    np.testing.assert_allclose(stress, want, rtol=0, atol=1e-10 * np.abs(want).max())
    # and the update's stress is the stress of its state
    np.testing.assert_allclose(mat.stress_of(s1)[0], stress, rtol=0,
                               atol=1e-14 * np.abs(stress).max())


@pytest.mark.parametrize("frame", ["identity", "turned"])
def test_literal_localisation_sees_the_shear(frame):
    # the literal eq. (6) and the normal projection differ by the local shear: the same
    # increment gives branch vectors l + E l and l + diag(E) l (hand values), both with
    # the sqrt 2 of the Mandel shear components removed (from_mandel)
    s0, deps, _ = design_step("prestressed", frame, literal=True)
    l0 = read_state(s0)[0]
    for localisation, literal in (("literal", True), ("normal", False)):
        mat = one_meso(frame, PAR.with_overrides(localisation=localisation))
        mat._general_kernel = True
        l1 = read_state(run(mat, s0, deps)[2])[0]
        want = localise(l0, frame, deps, literal)
        # the increments l1 - l0 (about 1e-4 l) carry the rounding of l (1e-16 l): 1e-10
        np.testing.assert_allclose(l1 - l0, want - l0, rtol=1e-10, atol=0)
    # the shear part is not small against the tolerance: (E l)_i - E_ii l_i
    e = FRAMES[frame] @ from_mandel(deps) @ FRAMES[frame].T
    off = (e - np.diag(np.diag(e))) @ l0
    assert np.abs(off).min() > 1e-3 * np.abs(localise(l0, frame, deps, True) - l0).max()


# -- volume factor ------------------------------------------------------------------------
def hand_update(frame, start, deps, literal=False):
    """Forward hand model of one elastic or sliding step: stress and end state."""
    br, ha, hb, eps_v = start
    ln = localise(br, frame, deps, literal)
    ha_n = hexagon_step(ln[0], ln[1], *ha)
    hb_n = hexagon_step(ln[0], ln[2], *hb)
    eps_vn = eps_v - (deps[0] + deps[1] + deps[2])
    return hand_stress(frame, ln[0], ha_n[:3], hb_n[:3], eps_vn), ln, ha_n, hb_n


def test_isotropic_step_from_the_stress_free_state_includes_the_volume_change():
    # deps = -1e-4 (1, 1, 1): the hand value divides by V_m = V0 exp(-3e-4), which
    # differs from V0 by 3e-4, far beyond the 1e-10 of the comparison
    mat = one_meso("identity")
    br, ha, hb, eps_v = virgin()
    deps = np.array([-1e-4, -1e-4, -1e-4, 0.0, 0.0, 0.0])
    stress, _, s1 = run(mat, make_state(br, ha, hb), deps)
    want, ln, ha_n, hb_n = hand_update("identity", virgin(), deps)
    assert ha_n[3] == 0.0 and hb_n[3] == 0.0  # elastic
    assert TR - ha_n[0] > 1e-4 * TR  # overlap large enough for the 1e-10 below
    assert s1[0, 0] == pytest.approx(3e-4, rel=1e-14)
    # bisection to round-off in the hand model, Newton to < 1e-14 2 r_g in the kernel on
    # overlaps >= 1e-4 2 r_g: 1e-10 relative
    np.testing.assert_allclose(stress, want, rtol=0, atol=1e-10 * np.abs(want).max())
    without_j = want * math.exp(-3e-4)
    assert np.abs(without_j - want).max() > 1e5 * 1e-10 * np.abs(want).max()


def test_stored_volumetric_strain_scales_stress_and_tangent():
    # eq. (16) with V_m = V0 exp(-eps_v): the stored eps_v enters only through 1/V_m, so
    # the same meso state with eps_v larger by 0.05 gives stress and tangent larger by
    # exp(0.05) (both the meso part and the volumetric term of the tangent scale)
    mat = one_meso("turned")
    br, ha, hb, _ = prestressed()
    deps = np.array([-2e-5, 1e-5, 0.5e-5, 1e-5, -2e-5, 3e-5])
    out = [run(mat, make_state(br, ha, hb, eps_v=ev), deps, tangent=True) for ev in (0.0, 0.05)]
    # identical meso update: only the last multiplication differs (round-off)
    np.testing.assert_allclose(out[1][0], math.exp(0.05) * out[0][0], rtol=0,
                               atol=1e-14 * np.abs(out[1][0]).max())
    np.testing.assert_allclose(out[1][1], math.exp(0.05) * out[0][1], rtol=0,
                               atol=1e-14 * np.abs(out[1][1]).max())


@pytest.mark.parametrize("frame", ["identity", "turned"])
@pytest.mark.parametrize("localisation, general", CASES)
def test_tangent_against_central_differences_of_the_hand_stress(frame, localisation, general):
    # d stress / d deps of the kernel against central differences of the HAND model,
    # which carries the volume factor J = exp(tr deps): its derivative adds
    # -stress (x) (1, 1, 1, 0, 0, 0) to the tangent
    literal = localisation == "literal"
    mat = one_meso(frame, PAR.with_overrides(localisation=localisation))
    mat._general_kernel = general
    start = prestressed()
    deps = np.array([-2e-5, 1e-5, 0.5e-5, 1e-5, -2e-5, 3e-5])
    stress, tg, s1 = run(mat, make_state(*start[:3], eps_v=start[3]), deps, tangent=True)
    assert read_state(s1)[3] == 0  # elastic step
    # h = 3e-7 is 1e-3 of the overlaps (>= 3.5e-4): truncation ~1e-10 of C; the rounding
    # of d' (1e-16 2 r_g) divided by h is ~1e-10 of C too (measured 1e-10 to 5e-10)
    h = 3e-7
    fd = np.zeros((6, 6))
    for q in range(6):
        dp, dm = deps.copy(), deps.copy()
        dp[q] += h
        dm[q] -= h
        fd[:, q] = (hand_update(frame, start, dp, literal)[0]
                    - hand_update(frame, start, dm, literal)[0]) / (2 * h)
    scale = np.abs(tg).max()
    # tolerance 1e-7 max|C| (as in test_kernel.py); the volumetric term (max|stress|,
    # 4e-3 to 8e-3 of max|C| here) is at least 1e3 times larger, so dropping it fails
    assert np.abs(tg - fd).max() < 1e-7 * scale
    assert np.abs(stress).max() > 1e3 * 1e-7 * scale


# -- opening of each contact --------------------------------------------------------------
def opening_case(contact):
    """A start state and an increment that open exactly ``contact`` (1-4).

    The hexagon of that contact (A for 1, 2; B for 3, 4) is lightly loaded (overlap
    2e-4 2 r_g at alpha = 50 deg, T = 0); the other shares l1 at alpha = 49.8 deg, which
    makes its overlaps about 3e-3 2 r_g. A stretch along n of 2e-4 rotates the light
    hexagon inwards until it slides with xi = -1 (T1 < 0); then N2 = N1 (cos - tan(phi_g)
    (1 + sin)) has the opposite sign of N1: contact 2 (4) opens while 1 (3) stays closed.
    A stretch of 4e-4 makes N1 < 0: contact 1 (3) opens, 2 (4) stays closed.
    """
    light = (TR * (1.0 - 2e-4), ALPHA0, 0.0)
    l1, lt = balanced_branch(*light)
    a_heavy = math.radians(49.8)
    d_heavy = d_for_l1(l1, a_heavy)
    heavy = (d_heavy, a_heavy, 0.0)
    lh = 2.0 * d_heavy * math.sin(a_heavy)
    if contact in (1, 2):
        br, ha, hb = np.array([l1, lt, lh]), light, heavy
    else:
        br, ha, hb = np.array([l1, lh, lt]), heavy, light
    deps = np.array([2e-4 if contact in (2, 4) else 4e-4, 0.0, 0.0, 0.0, 0.0, 0.0])
    return (br, ha, hb, 0.0), deps


def overlaps(l1, hexagon):
    """Normal overlaps ``2 r_g - d`` of the two contacts of a hexagon, eqs. (8), (A2)."""
    d, a = hexagon[0], hexagon[1]
    return TR - d, TR - (l1 - 2.0 * d * math.cos(a))


@pytest.mark.parametrize("contact", [1, 2, 3, 4])
def test_hand_opening_cases_open_exactly_one_contact(contact):
    start, deps = opening_case(contact)
    _, ln, ha, hb = hand_update("identity", start, deps)
    ov = np.array(overlaps(ln[0], ha) + overlaps(ln[0], hb)) / TR
    # the band of the criterion is 1e-12 2 r_g: the open contact is 1e7 beyond it, the
    # others are closed by at least 1e5 times it
    assert ov[contact - 1] < -1e-5
    assert np.all(np.delete(ov, contact - 1) > 1e-7)
    light = ha if contact in (1, 2) else hb
    assert light[3] == -1.0  # sliding with xi = -1 (inward rotation, T < 0)


@pytest.mark.parametrize("contact", [1, 2, 3, 4])
@pytest.mark.parametrize("buckling", ["meso", "hexagon"])
@pytest.mark.parametrize("event_mode", [True, False])
def test_opening_of_each_contact(contact, buckling, event_mode):
    mat = one_meso("identity", PAR.with_overrides(buckling=buckling), event_mode=event_mode)
    start, deps = opening_case(contact)
    s0 = make_state(*start[:3])
    stress, _, s1 = run(mat, s0, deps)
    want, ln, ha, hb = hand_update("identity", start, deps)
    st = read_state(s1)[3]
    in_a = contact in (1, 2)
    if buckling == "meso":
        opened = (True, True)  # the whole meso-structure
    else:
        opened = (in_a, not in_a)
    bits_flag = (K.FLAG_A if opened[0] else 0) | (K.FLAG_B if opened[1] else 0)
    bits_buckled = (K.BUCKLED_A if opened[0] else 0) | (K.BUCKLED_B if opened[1] else 0)
    if event_mode:
        # flagged only; the buckled set is frozen, the flagged hexagon keeps following the
        # contact law: state and stress are those of the hand model with both hexagons
        assert st & (K.FLAG_A | K.FLAG_B) == bits_flag
        assert st & (K.BUCKLED_A | K.BUCKLED_B) == 0
        br, ha_k, hb_k, _ = read_state(s1)
        np.testing.assert_allclose(br, ln, rtol=1e-14)
        for got, hand in ((ha_k, ha), (hb_k, hb)):
            for o_got, o_hand in zip(overlaps(br[0], got), overlaps(ln[0], hand), strict=True):
                # overlaps >= 1e-5 2 r_g here, Newton to 1e-14 2 r_g: 1e-8 relative
                assert o_got == pytest.approx(o_hand, rel=1e-8)
        # sliding bits: the light hexagon slides (hand: xi = -1), the heavy one does not
        assert bool(st & K.SLIDE_A) == (ha[3] != 0.0)
        assert bool(st & K.SLIDE_B) == (hb[3] != 0.0)
        np.testing.assert_allclose(stress, want, rtol=0, atol=1e-8 * np.abs(want).max())
    else:
        assert st & (K.BUCKLED_A | K.BUCKLED_B) == bits_buckled
        assert st & (K.FLAG_A | K.FLAG_B) == 0
        # a buckled hexagon carries no stress: what is left is the other hexagon's share
        eps_v = -deps[:3].sum()
        left = hand_stress("identity", ln[0], ha[:3], hb[:3], eps_v,
                           alive=(not opened[0], not opened[1]))
        np.testing.assert_allclose(stress, left, rtol=0,
                                   atol=1e-8 * np.abs(want).max())
        if buckling == "meso":
            assert np.all(stress == 0.0)
