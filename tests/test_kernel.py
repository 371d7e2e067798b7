"""The 3D-H kernel: physics and numbers (H3D-NOTES §2-4, §6), never pasted outputs."""

import math

import numpy as np
import pytest

from h3d_fenicsx.law import layout as K
from h3d_fenicsx.law.h3d import H3DMaterial
from h3d_fenicsx.law.hexagon import hex_step
from h3d_fenicsx.law.kernel_numpy import numpy_update
from h3d_fenicsx.law.material import mandel_from_tensor, tensor_from_mandel
from h3d_fenicsx.law.orientations import orientation_set
from h3d_fenicsx.law.parameters import H3DParameters

# A fixed set (the calibration's starting point), so that these numerical checks
# do not move when the shipped defaults are recalibrated.
PAR = H3DParameters(kn=1.5e5, kt_over_kn=0.5, phi_g=27.0, e0=0.53, r_g=3.0e-4)
P0 = 200e3
ISO = np.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0])


def material(name="product:8x8x8", params=PAR, **kw):
    return H3DMaterial(params, orientation_set(name), **kw)


def step(mat, s0, de, tangent=False):
    de = np.ascontiguousarray(np.broadcast_to(de, (s0.shape[0], 6)), dtype=float)
    st = np.zeros((s0.shape[0], 6))
    tg = np.zeros((s0.shape[0], 6, 6)) if tangent else None
    s1 = np.empty_like(s0)
    mat.update(de, s0, st, tg, s1)
    return st, tg, s1


def preload(mat, p0=P0, n=1):
    """Isotropic compression from the stress-free state to p0 (Newton on the last step)."""
    s = mat.initial_state(n)
    while True:
        st, _, s1 = step(mat, s, -1e-4 * ISO)
        if -st[0, 0] > p0:
            break
        s = s1
    x = -1e-4
    for _ in range(20):
        st, tg, s1 = step(mat, s, x * ISO, tangent=True)
        r = -st[0, :3].mean() - p0
        if abs(r) < 1e-10 * p0:
            return s1
        x += r / tg[0, :3, :3].sum() * 3
    raise AssertionError("isotropic preload did not converge")


def shear(ea=-1e-4, lateral=0.45):
    """A prescribed strain increment: axial compression with lateral expansion."""
    return np.array([ea, -lateral * ea, -lateral * ea, 0.0, 0.0, 0.0])


@pytest.fixture(scope="module")
def iso8():
    mat = material(event_mode=False)
    return mat, preload(mat)


# -- isotropy -------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["product:8x8x8", "turned:8x8x8", "default"])
def test_isotropic_increment_gives_isotropic_stress(name):
    mat = material(name)
    s = mat.initial_state(1)
    for _ in range(6):
        st, tg, s = step(mat, s, -2e-4 * ISO, tangent=True)
        scale = abs(st[0, 0])
        assert np.ptp(st[0, :3]) < 1e-13 * scale
        assert np.abs(st[0, 3:]).max() < 1e-13 * scale
    # the tangent is isotropic too: C = 3K J + 2G (I - J)
    t = tg[0]
    lam, mu2 = t[0, 1], t[3, 3]
    iso = np.zeros((6, 6))
    iso[:3, :3] = lam
    iso += np.eye(6) * mu2
    assert np.abs(t - iso).max() < 1e-12 * np.abs(t).max()
    assert t[0, 0] - t[0, 1] == pytest.approx(mu2, rel=1e-12)
    q = mat.quantities(s)
    assert q["sliding_fraction"][0] == 0.0 and q["buckled_fraction"][0] == 0.0
    # void ratio (H3D-NOTES §3): e = (1 + e0) J - 1 with J = exp(sum of volumetric increments)
    assert q["void_ratio"][0] == pytest.approx((1 + PAR.e0) * math.exp(-6 * 6e-4) - 1, rel=1e-14)


def test_preload_is_stress_free_start_and_micro_elastic(iso8):
    mat, s = iso8
    q = mat.quantities(s)
    # paper section 4.2 / Fig. 12a: no sliding or buckling at the end of isotropic compression
    assert q["sliding_fraction"][0] == 0.0 and q["buckled_fraction"][0] == 0.0
    np.testing.assert_allclose(mat.stress_of(s)[0], -P0 * ISO, atol=1e-9 * P0)
    # the early contraction is of order p0 / (kn / r_g) (H3D-NOTES §6)
    ev = q["volumetric_strain"][0]
    assert -10 * P0 / PAR.kn_over_r_g < ev < -0.1 * P0 / PAR.kn_over_r_g
    init = mat.initial_state(1)
    assert np.all(mat.stress_of(init) == 0.0)
    ms = mat.meso_state(init)
    assert np.all(ms["d1"] == 2 * PAR.r_g) and np.allclose(ms["alpha_a"], PAR.alpha0)


# -- hexagon stiffness ----------------------------------------------------------------
def _hexagon_forces(d1, s, c, t1):
    n1 = PAR.kn * (2 * PAR.r_g - d1)
    return np.array([n1 * c + t1 * s, n1 * s - t1 * c])  # eqs. (9a), (9b)


def _fd_hexagon(fun, l1, l2, d1, s, c, t1, h):
    mu = PAR.tan_phi_g
    out = np.zeros((2, 2))
    for j in range(2):
        fs = []
        for sign in (1.0, -1.0):
            dl = np.zeros(2)
            dl[j] = sign * h
            r = fun(l1, l2, dl[0], dl[1], d1, s, c, t1, PAR.kn, PAR.kt, mu, 2 * PAR.r_g)
            fs.append(_hexagon_forces(r[0], r[1], r[2], r[3]))
            slid = r[4]
        out[:, j] = (fs[0] - fs[1]) / (2 * h)
    return out, slid


def _loaded_hexagon(alpha_deg, t_ratio):
    r, kn = PAR.r_g, PAR.kn
    d1 = 2 * r * (1 - 2e-4)
    a = math.radians(alpha_deg)
    s, c = math.sin(a), math.cos(a)
    t1 = t_ratio * PAR.tan_phi_g * kn * (2 * r - d1)
    n1 = kn * (2 * r - d1)
    n2 = n1 * c + t1 * (1 + s)  # balance (9c) with G2 = T1
    d2 = 2 * r - n2 / kn
    return d2 + 2 * d1 * c, 2 * d1 * s, d1, s, c, t1


@pytest.mark.parametrize("alpha, t_ratio", [(48.12, 0.3), (60.0, -0.5), (45.6, 0.0)])
def test_elastic_hexagon_stiffness_eq_b4(alpha, t_ratio):
    l1, l2, d1, s, c, t1 = _loaded_hexagon(alpha, t_ratio)
    kn, kt = PAR.kn, PAR.kt
    f1a, f2 = _hexagon_forces(d1, s, c, t1)
    b = kt * d1  # elastic: A = 0, B = kt d1 (eq. A4)
    det = 2 / kn * (b * s * (s + 1) - f2 * s + kn * d1 * c * c + 2 * kn * d1)  # |D| (App. B)
    k11 = 2 * (f2 * s - kn * d1 * c * c - kt * d1 * s * s)  # eq. (B4)
    k12 = (kt * d1 * s - f2) * 3 * c - c * (b * s + b - f2 + 2 * kn * d1 * s)
    k21 = 2 * (kt - kn) * d1 * s * c - 2 * f1a * s
    k22 = (f1a - kt * d1 * c) * 3 * c - s * (b * s + b - f2 + 2 * kn * d1 * s)
    kb4 = np.array([[k11, k12], [k21, k22]]) / det
    h = 1e-7 * l1  # central differences on tiny increments (1e-3 of the overlap)
    fd, slid = _fd_hexagon(hex_step, l1, l2, d1, s, c, t1, h)
    assert not slid
    assert np.abs(fd - kb4).max() < 1e-7 * np.abs(kb4).max()


def test_plastic_hexagon_stiffness_notes_general_form():
    # H3D-NOTES §2: in the plastic regime (B4) is wrong; the general form holds
    l1, l2, d1, s, c, t1 = _loaded_hexagon(50.0, 1.0)  # on the cone, T1 > 0
    kn, mu = PAR.kn, PAR.tan_phi_g
    f1a, f2 = _hexagon_forces(d1, s, c, t1)
    a, b = kn * mu, 0.0  # xi = +1
    det = 2 / kn * ((b * s + a * d1 * c) * (s + 1) - f2 * s + kn * d1 * c * c + 2 * kn * d1)
    x = np.array([2 * d1 * c, (b * (1 + s) - f2) / kn + 2 * d1 * s]) / det
    y = np.array([-2 * s, a * (1 + s) / kn + 3 * c]) / det
    kgen = np.array([(-kn * c - a * s) * x + (b * s - f2) * y,
                     (-kn * s + a * c) * x + (f1a - b * c) * y])
    # increment that keeps it sliding forward: opening the hexagon (dl2 > 0 turns alpha up)
    h = 1e-7 * l1
    base = np.array([-h, 3 * h])  # widening the hexagon: stays on the sliding branch
    out = np.zeros((2, 2))
    for j in range(2):
        fs = []
        for sign in (1.0, -1.0):
            dl = base.copy()
            dl[j] += sign * 0.1 * h
            r = hex_step(l1, l2, dl[0], dl[1], d1, s, c, t1, kn, PAR.kt, mu, 2 * PAR.r_g)
            assert r[4], "expected sliding"
            fs.append(_hexagon_forces(*r[:4]))
        out[:, j] = (fs[0] - fs[1]) / (0.2 * h)
    # and it differs from the elastic closed form (B4): the notes' point
    assert abs(kgen[1, 1]) < 0.9 * abs(
        ((f1a - PAR.kt * d1 * c) * 3 * c - s * (PAR.kt * d1 * (s + 1) - f2 + 2 * kn * d1 * s))
        / (2 / kn * (PAR.kt * d1 * s * (s + 1) - f2 * s + kn * d1 * c * c + 2 * kn * d1)))
    assert np.abs(out - kgen).max() < 1e-6 * np.abs(kgen).max()


# -- invariants along a path with sliding and buckling ---------------------------------
def _run_path(mat, s, de, nsteps):
    states = []
    for _ in range(nsteps):
        _, _, s = step(mat, s, de)
        states.append(s)
    return states


def _balance_residual(mat, s):
    ms = mat.meso_state(s)
    res = []
    for n1, n2, t, a, dead in (("n1", "n2", "t1", "alpha_a", "buckled_a"),
                               ("n3", "n4", "t3", "alpha_b", "buckled_b")):
        al = np.radians(ms[a])
        r = ms[n2] - ms[n1] * np.cos(al) - ms[t] * (1 + np.sin(al))
        res.append(np.abs(r[~ms[dead]]) / (PAR.kn * 2 * PAR.r_g * 1e-3))
    return max(x.max(initial=0.0) for x in res)


def _scrambled_buckled(s):
    """``s`` with every stored field of the buckled hexagons replaced by nonsense.

    Hexagon A: d1, T1; B: d3, T3; l1, l2, l3 too when both are buckled (a buckled
    hexagon of a living meso-structure still moves with its branch vector, and the
    angle of eq. 8 comes from it). The status bytes are kept.
    """
    out = s.copy()
    k = (s.shape[1] - K.NX) * 8 // (8 * K.NFIELDS + 1)
    while K.state_size(k, False) > s.shape[1]:
        k -= 1
    st = K.status(out, k).astype(np.int64)
    dead_a, dead_b = (st & K.BUCKLED_A) != 0, (st & K.BUCKLED_B) != 0
    for dead, fields in ((dead_a, (K.D1, K.T1)), (dead_b, (K.D3, K.T3)),
                         (dead_a & dead_b, (K.L1, K.L2, K.L3))):
        for f in fields:
            view = K.field(out, k, f)
            view[...] = np.where(dead, 0.37 + 1e3 * f, view)
    return out


@pytest.mark.parametrize("event_mode", [False, True])
def test_fields_of_buckled_meso_structures_are_never_read(event_mode):
    """The vectorised kernel (one sub-step) reads and writes the living meso-structures
    only: nonsense in the fields of the buckled ones changes neither the stress nor the
    tangent nor the living part of the end state, and ``canonical_state`` makes states
    that differ only there equal bit for bit."""
    mat = material("turned:6x6x8", event_mode=event_mode, n_substeps=1)
    s = preload(mat)
    for _ in range(40):
        _, _, s = step(mat, s, shear(-2e-4))
        mat.commit_events(s)
    k = mat.orientations.size
    dead = (K.status(s, k) & K.BUCKLED) == K.BUCKLED
    assert 0.2 < dead.mean() < 0.9
    scrambled = s.copy()
    records = scrambled[:, K.NX:K.NX + K.NFIELDS * k].reshape(1, k, K.NFIELDS)
    records[dead] = np.pi * 1e3  # nonsense where nothing reads
    a, b = step(mat, s, shear(-2e-4), tangent=True), step(mat, scrambled, shear(-2e-4),
                                                           tangent=True)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert not np.array_equal(s, scrambled)
    np.testing.assert_array_equal(mat.canonical_state(s), mat.canonical_state(scrambled))
    np.testing.assert_array_equal(mat.canonical_state(a[2]), mat.canonical_state(b[2]))
    c = mat.canonical_state(s)
    live = ~dead[0]
    np.testing.assert_array_equal(c[0, K.NX:K.NX + 7 * k].reshape(k, 7)[live],
                                  s[0, K.NX:K.NX + 7 * k].reshape(k, 7)[live])
    assert not c[0, K.NX:K.NX + 7 * k].reshape(k, 7)[dead[0]].any()
    np.testing.assert_array_equal(mat.stress_of(c), mat.stress_of(s))


@pytest.mark.parametrize("buckling", ["meso", "hexagon"])
def test_invariants_on_every_meso_structure(buckling):
    mat = material("turned:6x6x8", PAR.with_overrides(buckling=buckling), event_mode=False,
                   n_substeps=2)
    s = preload(mat)
    rot = mat.orientations.mandel_rotations()
    m0 = mat.meso_state(s)
    lfac = np.ones((mat.orientations.size, 3))
    tr, mu = 2 * PAR.r_g, PAR.tan_phi_g
    seen_slide = seen_buckle = 0.0
    de = shear(-2e-4)
    buckled_before = np.zeros((1, mat.orientations.size), bool)
    for sk in _run_path(mat, s, de, 60):
        ms = mat.meso_state(sk)
        q = mat.quantities(sk)
        seen_slide = max(seen_slide, q["sliding_fraction"][0])
        seen_buckle = max(seen_buckle, q["buckled_fraction"][0])
        # affine branch vector of the normal projection: l_i *= (1 - e_i / nsub)^nsub
        e = rot[:, :3, :] @ (-de)
        lfac *= (1 - e / 2) ** 2
        ba, bb = ms["buckled_a"][0], ms["buckled_b"][0]
        live = ~(ba & bb)
        for i, name in enumerate(("l1", "l2", "l3")):
            np.testing.assert_allclose(ms[name][0][live], (m0[name][0] * lfac[:, i])[live],
                                       rtol=1e-12)
        # immediate buckling: no live hexagon keeps an open contact (overlaps 2 r_g - d of
        # contacts 1-4 from the stored d1, d3 and eq. (8) for d2, d4, at most the band
        # 1e-12 2 r_g below zero), and the contact forces of live hexagons stay inside the
        # Coulomb cone |T| <= tan(phi_g) N1 (to round-off)
        for d1, d2, t, dead in (("d1", "d2", "t1", ba), ("d3", "d4", "t3", bb)):
            ok = ~dead
            assert np.all(tr - ms[d1][0][ok] >= -1e-12 * tr)
            assert np.all(tr - ms[d2][0][ok] >= -1e-12 * tr)
            n1 = PAR.kn * (tr - ms[d1][0][ok])
            assert np.all(np.abs(ms[t][0][ok]) <= mu * n1 * (1 + 1e-12) + 1e-15)
        # buckled hexagons carry no stress: whatever they store does not enter eq. (16)
        np.testing.assert_array_equal(mat.stress_of(_scrambled_buckled(sk)), mat.stress_of(sk))
        # buckling is irreversible
        now = ms["buckled_a"] | ms["buckled_b"]
        assert np.all(now[buckled_before])
        buckled_before = now
    assert seen_slide > 0.2 and seen_buckle > 0.2
    if buckling == "hexagon":  # hexagons buckled alone were seen (the scrambling mattered)
        assert np.any(ms["buckled_a"] != ms["buckled_b"])


def test_balance_row_holds_after_every_step():
    # the implicit sub-step solves (9c) with G2 = T1 (Newton to 1e-13 2 r_g in d1): the
    # residual stays at round-off, even with one sub-step per increment and sliding
    for nsub in (1, 3):
        mat = material("turned:4x4x4", event_mode=False, n_substeps=nsub)
        s = preload(mat)
        assert _balance_residual(mat, s) < 1e-8
        worst = 0.0
        for sk in _run_path(mat, s, shear(-1e-4, 0.3), 40):
            worst = max(worst, _balance_residual(mat, sk))
        assert mat.quantities(sk)["sliding_fraction"][0] > 0.1
        assert worst < 1e-8  # against 1e-3 kn 2 r_g (N is of that order)


# -- frame invariance, axisymmetry, reversibility --------------------------------------
def _rotation(seed):
    q, _ = np.linalg.qr(np.random.default_rng(seed).standard_normal((3, 3)))
    return q * np.sign(np.linalg.det(q))


@pytest.mark.parametrize("name, tol", [("product:8x8x8", 1e-9), ("turned:8x8x8", 1e-9),
                                       ("product:12x12x12", 1e-10)])
def test_frame_invariance_elastic(name, tol):
    mat = material(name)
    s = preload(mat)
    q = _rotation(3)
    de = mandel_from_tensor(tensor_from_mandel(np.array([-2e-6, 1e-6, 0.5e-6, 3e-7, -2e-7, 4e-7])))
    dq = mandel_from_tensor(q @ tensor_from_mandel(de) @ q.T)
    sa, sb = s.copy(), s.copy()
    for _ in range(3):
        st_a, _, sa = step(mat, sa, de)
        st_b, _, sb = step(mat, sb, dq)
    assert mat.quantities(sa)["sliding_fraction"][0] == 0.0  # still elastic
    rotated = mandel_from_tensor(q @ tensor_from_mandel(st_a[0]) @ q.T)
    # H3D-NOTES §6: 1e-9 (8^3) and 1e-13 (12^3) relative, while elastic, for explicit
    # (linear in the increment) sub-steps; the implicit sub-step is nonlinear in the
    # increment (exact geometry), which the 12^3 quadrature integrates to about 6e-12
    assert np.abs(st_b[0] - rotated).max() < tol * np.abs(st_a[0]).max()


def test_axisymmetric_loading_theta_drops_out():
    mats = [material(n, event_mode=False) for n in ("product:8x8x8", "axisym:8x8",
                                                     "axisym:8x8+sym", "product:8x8x8+sym")]
    states = [preload(m) for m in mats]
    de = shear(-2e-4)
    sliding = buckled = 0.0
    for _ in range(40):
        out = []
        for i, m in enumerate(mats):
            st, _, states[i] = step(m, states[i], de)
            out.append(st[0])
        for o in out[1:]:
            np.testing.assert_allclose(o, out[0], rtol=0, atol=1e-9 * np.abs(out[0]).max())
        q = mats[0].quantities(states[0])
        sliding = max(sliding, q["sliding_fraction"][0])
        buckled = max(buckled, q["buckled_fraction"][0])
        qa = mats[1].quantities(states[1])
        assert qa["buckled_fraction"][0] == pytest.approx(q["buckled_fraction"][0], abs=1e-12)
    assert sliding > 0.2 and buckled > 0.2
    with pytest.raises(ValueError, match="axisymmetric about x1"):
        step(mats[1], states[1], np.array([-1e-5, 0, 1e-6, 0, 0, 0]))


def test_elastic_reversibility_of_small_cycle(iso8):
    mat, s0 = iso8
    de = np.array([-1e-6, 0.4e-6, 0.3e-6, 1e-7, 0.0, -2e-7])
    s = s0
    for _ in range(5):
        _, _, s = step(mat, s, de)
    assert mat.quantities(s)["sliding_fraction"][0] == 0.0
    for _ in range(5):
        st, _, s = step(mat, s, -de)
    # the tangential force follows the path (kt d1 times the rotation increment): the
    # cycle closes to second order in the increment
    assert np.abs(st[0] + P0 * ISO).max() < 1e-7 * P0
    m0, m1 = mat.meso_state(s0), mat.meso_state(s)
    tr = 2 * PAR.r_g
    np.testing.assert_allclose(tr - m1["d1"], tr - m0["d1"], rtol=1e-7)  # overlaps
    np.testing.assert_allclose(tr - m1["d4"], tr - m0["d4"], rtol=1e-7)
    np.testing.assert_allclose(m1["alpha_a"], m0["alpha_a"], rtol=0, atol=1e-8)
    np.testing.assert_allclose(m1["t1"], m0["t1"], rtol=0, atol=1e-6 * np.abs(m0["n1"]).max())
    np.testing.assert_allclose(m1["t3"], m0["t3"], rtol=0, atol=1e-6 * np.abs(m0["n1"]).max())


# -- tangent ----------------------------------------------------------------------------
def _fd_tangent(mat, s, de, h):
    fd = np.zeros((6, 6))
    for q in range(6):
        dp, dm = de.copy(), de.copy()
        dp[q] += h
        dm[q] -= h
        fd[:, q] = (step(mat, s, dp)[0][0] - step(mat, s, dm)[0][0]) / (2 * h)
    return fd


#: Step of the central differences on each Mandel component of deps. Measured errors
#: (max norm, relative to max|C|): noise of the balance solve (about 1e-16 2 r_g on d1
#: against overlaps of about 4e-4 2 r_g) over h, 1e-8 at h = 1e-8 and at most 3e-9 at
#: this h; truncation below 1e-9 up to h = 1e-6. No contact changes regime (elastic /
#: sliding) within +-h up to h = 1e-6 in the sliding steps below (at 3e-6 one does).
FD_STEP = 3e-7
#: Tolerance of the tangent, relative to max|C| in the max norm: 30 times the measured
#: error, and 6e3 times below the volumetric term stress (x) (1, 1, 1, 0, 0, 0) here.
FD_TOL = 1e-7


@pytest.mark.parametrize("localisation, general", [("normal", False), ("normal", True),
                                                   ("literal", True)])
def test_tangent_against_central_differences(localisation, general):
    par = PAR.with_overrides(localisation=localisation)
    mat = material("turned:6x6x8", par, event_mode=True, n_substeps=3)
    mat._general_kernel = general
    s = preload(mat)
    de = np.array([-3e-6, 1e-6, 1.5e-6, 5e-7, -3e-7, 2e-7])
    st, tg, s1 = step(mat, s, de, tangent=True)
    assert mat.quantities(s1)["sliding_fraction"][0] == 0.0  # elastic regime
    fd = _fd_tangent(mat, s, de, FD_STEP)
    scale = np.abs(tg[0]).max()
    assert np.abs(tg[0] - fd).max() < FD_TOL * scale
    assert np.abs(st[0]).max() > 1e3 * FD_TOL * scale  # the volumetric term is resolved
    # a state with > 20 % sliding (events flagged, buckled set frozen)
    for _ in range(40):
        _, _, s = step(mat, s, shear(-2e-4, 0.3))
        mat.commit_events(s)
        q = mat.quantities(s)
        if q["sliding_fraction"][0] > 0.25 and q["buckled_fraction"][0] > 0.0:
            break
    de = shear(-2e-4, 0.3) + np.array([0, 0, 0, 1e-6, 0, -2e-6])
    st, tg, s1 = step(mat, s, de, tangent=True)
    assert mat.quantities(s1)["sliding_fraction"][0] > 0.2
    assert mat.quantities(s1)["buckled_fraction"][0] > 0.0
    fd = _fd_tangent(mat, s, de, FD_STEP)
    assert np.abs(tg[0] - fd).max() < FD_TOL * np.abs(tg[0]).max()
    # from the same state, a reversed step unloads every contact elastically: its
    # tangent (also checked) differs from the sliding one by far more than the tolerance,
    # so a tangent of the wrong branch would fail the check above
    back = -0.1 * de
    _, tg_back, s2 = step(mat, s, back, tangent=True)
    assert mat.quantities(s2)["sliding_fraction"][0] == 0.0
    fd = _fd_tangent(mat, s, back, FD_STEP)
    assert np.abs(tg_back[0] - fd).max() < FD_TOL * np.abs(tg_back[0]).max()
    assert np.abs(tg_back[0] - tg[0]).max() > 1e4 * FD_TOL * np.abs(tg[0]).max()


def test_fast_and_general_kernels_agree():
    # the vectorised kernel (normal projection, one sub-step) against the scalar one: the
    # same equations, sums in another order and fused multiply-adds (round-off only)
    mats = [material("turned:6x6x8", event_mode=False, n_substeps=1) for _ in range(2)]
    mats[1]._general_kernel = True
    s = [preload(m, n=2) for m in mats]
    de = np.array([shear(-2e-4), [-2e-4, 1e-4, 0.5e-4, 3e-5, -2e-5, 1e-5]])
    for _ in range(15):
        out = [step(m, x, de, tangent=True) for m, x in zip(mats, s, strict=True)]
        s = [o[2] for o in out]
        np.testing.assert_allclose(out[0][0], out[1][0], rtol=0, atol=1e-12 * P0)
        np.testing.assert_allclose(out[0][1], out[1][1], rtol=0,
                                   atol=1e-12 * np.abs(out[0][1]).max())
        k = mats[0].orientations.size
        np.testing.assert_array_equal(K.status(s[0], k), K.status(s[1], k))


# -- buckling, events ------------------------------------------------------------------
def test_numpy_reference_agrees_through_buckling():
    # two implementations of the same algorithm (Numba kernel, vectorised NumPy), along a
    # path with sliding and buckling; the hand values of the single meso-structure are in
    # test_law_hand_values.py
    mat = material("turned:6x6x8", event_mode=False, n_substeps=2)
    s = preload(mat)
    p = PAR
    args = (mat.orientations.mandel_rotations(), mat.orientations.weights, p.kn, p.kt,
            p.tan_phi_g, 2 * p.r_g)
    sn = s[0].copy()
    for _ in range(40):
        st, _, s = step(mat, s, shear(-2e-4))
        stn, sn = numpy_update(shear(-2e-4), sn, *args, nsub=2, event_mode=False)
        np.testing.assert_allclose(stn, st[0], rtol=0, atol=1e-10 * P0)
        k = mat.orientations.size
        np.testing.assert_array_equal(K.status(sn[None], k), K.status(s, k))
        # the stress of the step is the stress carried by its end state
        np.testing.assert_allclose(mat.stress_of(s)[0], st[0], rtol=0, atol=1e-12 * P0)
    assert mat.quantities(s)["buckled_fraction"][0] > 0.3


def test_event_mode_symmetric_copies_commit_together():
    # full 8x8x8 product grid, loading axisymmetric about x1: the 8 theta copies of each
    # (phi, psi) are exact symmetric images, and so are the 8 meso-structure copies
    mat = material("product:8x8x8", event_mode=True)
    s = preload(mat)
    commits = 0
    stress_prev = mat.stress_of(s)[0]
    for _ in range(30):
        st, _, s1 = step(mat, s, shear(-2e-4))
        # frozen buckled set: the update buckles nothing, only flags
        np.testing.assert_array_equal(mat.meso_state(s1)["buckled_a"],
                                      mat.meso_state(s)["buckled_a"])
        np.testing.assert_allclose(mat.stress_of(s1)[0], st[0], atol=1e-9 * P0)
        s = s1
        pending = int(mat.pending_events(s)[0])
        n = mat.commit_events(s)
        assert n == pending
        assert mat.pending_events(s)[0] == 0
        before = s.copy()
        assert mat.commit_events(s) == 0  # idempotent
        np.testing.assert_array_equal(s, before)
        commits += n > 0
        b = mat.meso_state(s)["buckled_a"][0].reshape(8, 8, 8)  # [phi, theta, psi]
        assert np.all(b == b[:, :1, :]), "theta copies must buckle in the same commit"
        # the meso-structure group: psi -> psi + pi/2 (quarter turn about n) on 8 psi nodes
        assert np.all(b == np.roll(b, 2, axis=2)) and np.all(b == b[::-1][:, :, ::-1][:, :, [
            3, 2, 1, 0, 7, 6, 5, 4]])
        stress_prev = mat.stress_of(s)[0]
    assert commits >= 2
    assert mat.quantities(s)["buckled_fraction"][0] > 0.2
    assert np.all(np.isfinite(stress_prev))


def test_event_and_immediate_modes_agree_on_the_buckled_set_and_stay_irreversible():
    ev, im = material("turned:6x6x8"), material("turned:6x6x8", event_mode=False)
    se, si = preload(ev), preload(im)
    for _ in range(20):
        _, _, se = step(ev, se, shear(-1e-4))
        ev.commit_events(se)
        _, _, si = step(im, si, shear(-1e-4))
        be, bi = ev.meso_state(se)["buckled_a"], im.meso_state(si)["buckled_a"]
        # an immediate buckle happens at a sub-step, an event at the end of the step: the
        # same meso-structures are lost by the end of each step
        np.testing.assert_array_equal(be, bi)
    # going back does not revive anything
    nb = be.sum()
    for _ in range(10):
        _, _, se = step(ev, se, -shear(-1e-4))
        ev.commit_events(se)
    assert ev.meso_state(se)["buckled_a"].sum() >= nb


# -- interface --------------------------------------------------------------------------
def test_interface_contract():
    mat = material("product:4x4x4")
    assert mat.state_size == K.state_size(64, False) == K.NX + 7 * 64 + 8
    s0 = mat.initial_state(3)
    keep = s0.copy()
    de = np.tile(-1e-4 * ISO, (3, 1))
    stress, tangent, s1 = np.zeros((3, 6)), np.zeros((3, 6, 6)), np.zeros_like(s0)
    mat.update(de, s0, stress, tangent, s1)
    np.testing.assert_array_equal(s0, keep)  # state0 never written
    assert np.all(stress[:, 0] < 0)  # compression: negative stress (tension positive)
    np.testing.assert_allclose(s1[:, 1:7], de)  # strain = sum of increments
    with pytest.raises(ValueError, match="shape"):
        mat.update(de[:2], s0, stress, tangent, s1)
    with pytest.raises(ValueError, match="state1"):
        mat.update(de, s0, stress, None, s0)
    with pytest.raises(TypeError):
        mat.update(de.astype(np.float32), s0, stress, None, s1)
    mat.n_substeps = 0
    with pytest.raises(ValueError, match="n_substeps"):
        mat.update(de, s0, stress, None, s1)
    assert set(mat.quantities(s1)) == set(mat.quantity_names)
    d = mat.describe()
    assert d["material"] == "h3d" and d["n_orientations"] == 64 and d["e0"] == PAR.e0
    with pytest.raises(ValueError, match="normal"):
        H3DMaterial(PAR.with_overrides(localisation="literal"), orientation_set("default"))


@pytest.mark.parametrize("buckling", ["meso", "hexagon"])
def test_symmetry_reduced_set_gives_the_full_response(buckling):
    # general (non-axisymmetric) loading, through sliding and buckling: one representative
    # per class of the group of 8 (incl. the A/B swap) answers for the whole class
    par = PAR.with_overrides(buckling=buckling)
    full, red = (material(n, par, event_mode=False) for n in ("turned:6x6x8", "turned:6x6x8+sym"))
    assert red.orientations.size * 8 == full.orientations.size
    sf, sr = preload(full), preload(red)
    de = np.array([-2e-4, 1e-4, 0.4e-4, 3e-5, -2e-5, 4e-5])
    for _ in range(30):
        a, ta, sf = step(full, sf, de, tangent=True)
        b, tb, sr = step(red, sr, de, tangent=True)
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-9 * np.abs(a).max())
        np.testing.assert_allclose(tb, ta, rtol=0, atol=1e-9 * np.abs(ta).max())
    qf, qr = full.quantities(sf), red.quantities(sr)
    assert qf["buckled_fraction"][0] > 0.2 and qf["sliding_fraction"][0] > 0.1
    for key in ("buckled_fraction", "sliding_fraction", "mean_alpha_a", "mean_alpha_b"):
        assert qr[key][0] == pytest.approx(qf[key][0], abs=1e-9)


@pytest.mark.parametrize("name, buckling", [("turned:6x6x8", "hexagon"),
                                            ("turned:8x8x8+sym", "meso")])
def test_quantities_follow_the_meso_state(name, buckling):
    # The compiled statistics of quantities() against their definitions, evaluated from
    # meso_state with NumPy, on a state with buckled, sliding and flagged hexagons.
    mat = material(name, PAR.with_overrides(buckling=buckling), event_mode=True)
    s = np.repeat(preload(mat), 2, axis=0)
    for i in range(30):
        _, _, s = step(mat, s, shear(-2e-4, 0.3))
        if i % 4 != 3:
            mat.commit_events(s)
    for _ in range(50):  # then without committing, until some openings are pending
        _, _, s = step(mat, s, shear(-2e-4, 0.3))
        if np.all(mat.pending_events(s) > 0):
            break
    ms, q, w = mat.meso_state(s), mat.quantities(s), mat.orientations.weights
    ba, bb = ms["buckled_a"], ms["buckled_b"]
    expected = {
        "buckled_fraction": (ba.astype(float) + bb) @ w / 2,
        "sliding_fraction": (ms["sliding_a"] | ms["sliding_b"]) @ w,
        "flagged_fraction": (ms["flagged_a"] | ms["flagged_b"]) @ w,
    }
    sa, sb = ((~ba) * w * ms["alpha_a"]).sum(1), ((~bb) * w * ms["alpha_b"]).sum(1)
    na, nb = ((~ba) * w).sum(1), ((~bb) * w).sum(1)
    if mat.orientations.swaps_ab:
        sa = sb = sa + sb
        na = nb = na + nb
    expected["mean_alpha_a"], expected["mean_alpha_b"] = sa / na, sb / nb
    for key, value in expected.items():
        np.testing.assert_allclose(q[key], value, rtol=1e-12, err_msg=key)
    assert np.all(expected["buckled_fraction"] > 0) and np.all(expected["flagged_fraction"] > 0)
    assert np.all(expected["sliding_fraction"] > 0)


@pytest.mark.slow
@pytest.mark.parametrize("general", [False, True])
def test_threaded_update_is_bitwise_the_serial_one(general):
    # The thread-parallel loop over points computes every point with the
    # same code, so stress, tangent and state are bitwise equal (and stay so with events)
    mats = [material("turned:6x6x8", event_mode=True, threads=t) for t in (False, True)]
    for m in mats:
        m._general_kernel = general
    s = [np.repeat(preload(mats[0]), 5, axis=0) for _ in mats]
    de = np.array([shear(-2e-4 * (1 + 0.1 * i), 0.3 + 0.02 * i) for i in range(5)])
    for _ in range(25):
        out = [step(m, si, de, tangent=True) for m, si in zip(mats, s, strict=True)]
        for a, b in zip(out[0][:2], out[1][:2], strict=True):
            np.testing.assert_array_equal(a, b)
        # the states, but for the fields of buckled meso-structures (whatever the fresh
        # buffers held: no kernel reads them)
        np.testing.assert_array_equal(mats[0].canonical_state(out[0][2]),
                                      mats[0].canonical_state(out[1][2]))
        s = [o[2] for o in out]
        assert mats[0].commit_events(s[0]) == mats[1].commit_events(s[1])
    assert mats[0].quantities(s[0])["buckled_fraction"].min() > 0


def test_deviatoric_strain_quantity():
    # eps_d = sqrt(2/3 e:e): the axial strain of an isochoric triaxial strain, and
    # 2/sqrt(3) times the tensor shear strain; a volumetric strain adds nothing
    mat = material("turned:6x6x8")
    s = mat.initial_state(3)
    a, g = 0.02, 0.01
    s[0, 1:7] = [-a, a / 2, a / 2, 0, 0, 0]
    s[1, 1:7] = [0, 0, 0, 0, 0, math.sqrt(2) * g]
    s[2, 1:7] = [-a + 0.01, a / 2 + 0.01, a / 2 + 0.01, 0, 0, 0]
    ed = mat.quantities(s)["deviatoric_strain"]
    np.testing.assert_allclose(ed, [a, 2 * g / math.sqrt(3), a], rtol=1e-14)
