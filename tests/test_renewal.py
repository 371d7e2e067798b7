"""Renewal ``turnover``: what is regained, checked by physics and numbers.

The published law (``renewal = "none"``) must be untouched; with ``turnover`` the weights
stay positive and sum to one with the pool, nothing is regained under isotropic
increments, the rule is frame invariant, the tangent within a step is exact with the
per-point weights, and the material point agrees with the independent reference of
``tests/reference`` (written from the equations, importing nothing from the package),
which is itself checked against hand values of the published law (eqs. 20, B4).
"""

import math
import sys
from pathlib import Path

import numpy as np
import pytest
from reference import h3d_reference as ref
from tangent import central_differences

from h3d_fenicsx.law import layout as K
from h3d_fenicsx.law.h3d import H3DMaterial
from h3d_fenicsx.law.material import mandel_from_tensor, tensor_from_mandel
from h3d_fenicsx.law.orientations import OrientationSet, orientation_set
from h3d_fenicsx.law.parameters import H3DParameters
from h3d_fenicsx.law.renewal_kernel import alpha_of_void_ratio
from h3d_fenicsx.point.driver import DriverOptions
from h3d_fenicsx.point.laboratory import isotropic_compression, isotropic_then_drained

pytestmark = pytest.mark.serial  # material-point tests: not again under MPI

# The material-point fit of the ten KFS tests that started the calibration of the
# renewal (demos/report/critical_state.md), r_g of the package: only kn / r_g matters.
R_G = 3.0e-4
KFS = H3DParameters(kn=1.858e8 * R_G, kt_over_kn=0.893, phi_g=29.12, e0=0.70, r_g=R_G,
                    renewal="turnover", renewal_strain=0.0367, renewal_load=1.0)
P0 = 200e3
AXI = DriverOptions(axisymmetric=True)


def material(name="axisym:16x16+sym", params=KFS, **kw):
    return H3DMaterial(params, orientation_set(name), **kw)


def weights_and_pool(mat, state):
    k = mat.orientations.size
    w = state[:, K.weights_offset(k):K.weights_offset(k) + k]
    alive = (K.status(state, k).astype(np.int64) & K.BUCKLED_A) == 0
    return w, alive, 1.0 - np.where(alive, w, 0.0).sum(axis=1)


def test_published_law_has_no_renewal_block_and_is_never_touched():
    par = KFS.with_overrides(renewal="none")
    assert "renewal" not in par.to_dict() and "renewal_strain" not in par.to_dict()
    mat = material(params=par)
    k = mat.orientations.size
    assert mat.state_size == K.state_size(k, False) and not mat.renews
    # with the renewal: one weight per meso-structure and the strain of the last renewal
    assert material().state_size == K.state_size(k, False) + k + 6  # 1 more per meso-structure
    res = isotropic_then_drained(mat, P0, 0.01, 1e-3, options=AXI)
    s = res.state.copy()
    assert mat.commit_renewal(res.state) == 0
    assert np.array_equal(s, res.state)


def test_same_meso_state_with_and_without_renewal_under_isotropic_compression():
    none = material(params=KFS.with_overrides(renewal="none"))
    turn = material()
    a = isotropic_compression(none, P0, options=AXI).state
    b = isotropic_compression(turn, P0, options=AXI).state
    n = none.state_size
    # the meso-structures are bitwise those of the published law: nothing renewed
    assert np.array_equal(a, b[:, :n])
    w, alive, pool = weights_and_pool(turn, b)
    assert np.array_equal(w[0], turn.orientations.weights) and alive.all() and pool[0] == 0.0
    # a purely isotropic increment renews nothing, even with a pool
    s = b.copy()
    K.status(s, turn.orientations.size)[0, 0] = K.BUCKLED_A | K.BUCKLED_B
    s[0, 1:4] -= 1e-3
    before = s.copy()
    assert turn.commit_renewal(s) == 0
    assert np.array_equal(s[:, :n], before[:, :n])


@pytest.fixture(scope="module")
def drained():
    """Drained compression at 200 kPa to 15 % (dense, e0 = 0.70) with turnover."""
    mat = material()
    res = isotropic_then_drained(mat, P0, 0.15, 1e-3, options=AXI)
    return mat, res


def test_weights_positive_and_sum_to_one_with_the_pool(drained):
    mat, res = drained
    w, alive, pool = weights_and_pool(mat, res.state)
    assert (w[alive] > 0.0).all()
    assert 0.0 < pool[0] < 1.0
    assert abs(np.where(alive, w, 0.0).sum() + pool[0] - 1.0) < 1e-14
    # the law reports the pool as its buckled fraction
    assert mat.quantities(res.state)["buckled_fraction"][0] == pytest.approx(pool[0], abs=1e-14)
    # and meso_state the weights of the living ones (zero for the buckled)
    m = mat.meso_state(res.state)
    np.testing.assert_array_equal(m["weight"], np.where(alive, w, 0.0))


def test_renewal_is_frame_invariant():
    """A set and its rotated image, loaded by a strain history and its rotated image,
    renew alike: the stresses are rotated images, the weights are equal."""
    base = orientation_set("turned:6x6x8")
    q, _ = np.linalg.qr(np.random.default_rng(5).standard_normal((3, 3)))
    q *= np.sign(np.linalg.det(q))
    turned = OrientationSet("rotated", base.rotations @ q.T, base.weights)
    par = KFS.with_overrides(orientations="turned:6x6x8")
    ma, mb = H3DMaterial(par, base), H3DMaterial(par, turned)
    de = np.array([-4e-4, 1.5e-4, 1.0e-4, 5e-5, -3e-5, 2e-5])
    dq = mandel_from_tensor(q @ tensor_from_mandel(de) @ q.T)
    sa = isotropic_compression(ma, P0).state
    sb = isotropic_compression(mb, P0).state
    renewed = 0
    for _ in range(30):
        out = []
        for m, s, d in ((ma, sa, de), (mb, sb, dq)):
            st, s1 = np.zeros((1, 6)), np.empty_like(s)
            m.update(d[None, :].copy(), s, st, None, s1)
            m.commit_events(s1)
            renewed += m.commit_renewal(s1)
            s[:] = s1
            out.append(st[0])
        rotated = mandel_from_tensor(q @ tensor_from_mandel(out[0]) @ q.T)
        assert np.abs(out[1] - rotated).max() < 1e-9 * np.abs(out[0]).max()
    assert renewed == 60
    wa, alive_a, pool_a = weights_and_pool(ma, sa)
    wb, alive_b, pool_b = weights_and_pool(mb, sb)
    assert pool_a[0] > 0.01  # buckling happened and was partly regained
    assert np.array_equal(alive_a, alive_b)
    np.testing.assert_allclose(wb, wa, rtol=1e-9, atol=0)


def test_tangent_with_per_point_weights_against_central_differences(drained):
    """Within a step the law is the published one with the per-point weights: its
    consistent tangent must match central differences, from a renewed state."""
    mat_axi, res = drained
    par = KFS.with_overrides(orientations="turned:6x6x8")
    mat = H3DMaterial(par, orientation_set("turned:6x6x8"), n_substeps=2)
    s = isotropic_compression(mat, P0).state
    for _ in range(25):  # shear, commit, renew: weights become non-uniform
        s1, st = np.empty_like(s), np.zeros((1, 6))
        mat.update(np.array([[-4e-4, 1.5e-4, 1.5e-4, 0, 0, 0]]), s, st, None, s1)
        mat.commit_events(s1)
        mat.commit_renewal(s1)
        s = s1
    w, alive, pool = weights_and_pool(mat, s)
    assert np.ptp(w[alive] / mat.orientations.weights[alive[0]]) > 0.01
    de = np.array([-2e-4, 0.6e-4, 0.7e-4, 1e-6, 0.0, -2e-6])
    for d in (de, -0.1 * de):  # loading (sliding) and unloading (elastic)
        st, tg, s1 = np.zeros((1, 6)), np.zeros((1, 6, 6)), np.empty_like(s)
        mat.update(d[None, :].copy(), s, st, tg, s1)
        # at h >= 3e-7 one contact of the unloading step changes regime within +-h
        # (column 2 then errs by 3e-4); at 1e-7 the error is round-off (below 3e-9)
        h = 1e-7
        fd = central_differences(mat, s, d, h)
        assert np.abs(tg[0] - fd).max() < 1e-7 * np.abs(tg[0]).max()
    assert mat.quantities(s1)["sliding_fraction"][0] == 0.0  # the last one was elastic


def reference_law(params: H3DParameters, oset: OrientationSet) -> ref.Law:
    """The independent reference (tests/reference) on the package's parameters and set."""
    return ref.Law(kn=params.kn, kt=params.kt, phi_g=params.phi_g, r_g=params.r_g,
                   e0=params.e0, rotations=oset.rotations, weights=oset.weights,
                   axisymmetric=oset.axisymmetric, renewal=params.renewal == "turnover",
                   gamma_t=params.renewal_strain, chi=params.renewal_load)


def test_reference_imports_nothing_from_the_package():
    """Independence by construction: the reference's imports are the standard library,
    NumPy and SciPy (it gets the orientation set and parameters as plain arrays)."""
    import ast

    tree = ast.parse(Path(ref.__file__).read_text())
    names = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import)
             for a in n.names}
    names |= {n.module.split(".")[0] for n in ast.walk(tree)
              if isinstance(n, ast.ImportFrom) and n.module}
    assert names <= {"__future__", "math", "warnings", "dataclasses", "functools", "numpy",
                     "scipy"}, names


def test_reference_opening_angle_and_void_ratio_hand_values():
    """Eq. (20) and its domain in the reference: the values of H3D-NOTES §3."""
    for e0, deg in ((0.43, 45.61), (0.53, 48.12), (0.63, 50.79), (0.70, 52.80)):
        assert math.degrees(ref.alpha_of_void_ratio(e0)) == pytest.approx(deg, abs=0.005)
        par = KFS.with_overrides(e0=e0)
        assert math.degrees(reference_law(par, orientation_set("axisym:4x4")).alpha0) == \
            pytest.approx(par.alpha0, abs=1e-10)
    assert ref.void_ratio_of_alpha(ref.ALPHA_MIN) == pytest.approx(0.405, abs=5e-4)
    assert ref.void_ratio_of_alpha(ref.ALPHA_MAX) == pytest.approx(1.0895, abs=5e-5)
    assert math.degrees(ref.ALPHA_MAX) == pytest.approx(74.71, abs=0.005)


def _hexagon_forces(law, start, dl):
    """(F1a, F2) of eqs. (9a), (9b) after the reference's increment ``dl`` of one hexagon
    (start = l1, l2, d1, alpha, T1), and whether contact 1 slid."""
    l1, l2, d1, a, t1 = (np.array([v]) for v in start)
    x, al, t, slid, bad = ref.hexagon_increment(l1, l2, np.array([dl[0]]), np.array([dl[1]]),
                                                d1, a, t1, law)
    assert not bad[0]
    n1 = law.kn * (law.two_r - x[0])
    return np.array([n1 * math.cos(al[0]) + t[0] * math.sin(al[0]),
                     n1 * math.sin(al[0]) - t[0] * math.cos(al[0])]), bool(slid[0])


def test_reference_hexagon_stiffness_is_eq_B4_and_the_corrected_plastic_form():
    """The reference's hexagon increment, differentiated numerically: elastic, eq. (B4)
    (exact there); sliding, the general form of H3D-NOTES §2 (A = kn xi tan(phi_g),
    B = 0). Measured: 3e-11 (elastic, central, h = 1e-6 2 r) and 5e-9-7e-9 (sliding,
    one-sided Richardson, h = 1e-7 2 r) of the largest entry."""
    oset = orientation_set("axisym:16x16+sym")
    law = reference_law(KFS, oset)
    kn, kt, mu, two_r = law.kn, law.kt, law.mu, law.two_r

    def stiffness(d1, a, t1, big_a, big_b):
        s, c = math.sin(a), math.cos(a)
        n1 = kn * (two_r - d1)
        f1, f2 = n1 * c + t1 * s, n1 * s - t1 * c
        det = 2 / kn * ((big_b * s + big_a * d1 * c) * (s + 1) - f2 * s + kn * d1 * c * c
                        + 2 * kn * d1)
        x = np.array([2 * d1 * c, (big_b * (1 + s) - f2) / kn + 2 * d1 * s]) / det
        y = np.array([-2 * s, big_a * (1 + s) / kn + 3 * c]) / det
        return np.array([(-kn * c - big_a * s) * x + (big_b * s - f2) * y,
                         (-kn * s + big_a * c) * x + (f1 - big_b * c) * y]), np.array([f1, f2])

    # elastic: a hexagon A of the isotropically compressed point (T1 != 0), and (B4)
    pt, _ = ref.isotropic(law, P0)
    l1, l2, d1, a, t1 = pt.branch[0, 0], pt.branch[0, 1], pt.d[0, 0], pt.alpha[0, 0], pt.T[0, 0]
    assert abs(t1) > 0.05 * kn * (two_r - d1)
    s, c = math.sin(a), math.cos(a)
    f1, f2 = kn * (two_r - d1) * c + t1 * s, kn * (two_r - d1) * s - t1 * c
    bb = kt * d1  # B_1 of (A4), elastic (A_1 = 0)
    b4 = np.array([[2 * (f2 * s - kn * d1 * c * c - kt * d1 * s * s),
                    (kt * d1 * s - f2) * 3 * c - c * (bb * s + bb - f2 + 2 * kn * d1 * s)],
                   [2 * (kt - kn) * d1 * s * c - 2 * f1 * s,
                    (f1 - kt * d1 * c) * 3 * c - s * (bb * s + bb - f2 + 2 * kn * d1 * s)]])
    b4 /= 2 / kn * (bb * s * (s + 1) - f2 * s + kn * d1 * c * c + 2 * kn * d1)
    general, _ = stiffness(d1, a, t1, 0.0, kt * d1)
    np.testing.assert_allclose(general, b4, rtol=1e-12)
    h = 1e-6 * two_r
    fd = np.zeros((2, 2))
    for j in range(2):
        u = h * np.eye(2)[j]
        (fp, sp), (fm, sm) = (_hexagon_forces(law, (l1, l2, d1, a, t1), v) for v in (u, -u))
        assert not (sp or sm)
        fd[:, j] = (fp - fm) / (2 * h)
    assert np.abs(fd - b4).max() < 1e-8 * np.abs(b4).max()
    # sliding: a balanced hexagon on the Coulomb cone, pushed on along it
    d1, a = two_r * (1 - 1e-3), math.radians(55.0)
    s, c = math.sin(a), math.cos(a)
    n1 = kn * (two_r - d1)
    t1 = mu * n1
    l1 = two_r - (n1 * c + t1 * (1 + s)) / kn + 2 * d1 * c  # (9c) with G2 = T1, (8)
    k_pl, f0 = stiffness(d1, a, t1, kn * mu, 0.0)
    h = 1e-7 * two_r
    for u in (np.array([0.0, 1.0]), np.array([-1.0, 0.0])):
        (f_h, s1), (f_2h, s2) = (_hexagon_forces(law, (l1, 2 * d1 * s, d1, a, t1), m * h * u)
                                 for m in (1, 2))
        assert s1 and s2
        fd = 2 * (f_h - f0) / h - (f_2h - f0) / (2 * h)
        assert np.abs(fd - k_pl @ u).max() < 1e-6 * np.abs(k_pl).max()


def test_reference_isotropic_compression_equals_the_package():
    """Isotropic compression to 200 kPa in 20 stress increments: e(p) of the reference
    and of the package agree to 1e-12 (measured 1e-15 on both sets); the stress is
    isotropic and nothing buckles or is renewed."""
    for name in ("axisym:16x16+sym", "turned:8x8x8+sym"):
        oset = orientation_set(name)
        law = reference_law(KFS, oset)
        pt, es = ref.isotropic(law, P0)
        opts = AXI if oset.axisymmetric else DriverOptions()
        pkg = isotropic_compression(H3DMaterial(KFS, oset), P0, options=opts)
        assert len(es) == 20 and np.abs(np.array(es) - pkg.e[1:]).max() < 1e-12
        assert es[-1] < KFS.e0 - 1e-3  # it did compress
        sig = ref.stress(law, pt)
        assert np.abs(sig - P0 * np.eye(3)).max() < 1e-9 * P0
        assert not pt.buckled.any() and np.array_equal(pt.w, oset.weights)


def _reference_and_package(name, e0, eps_max):
    par = KFS.with_overrides(e0=e0)
    oset = orientation_set(name)
    law = reference_law(par, oset)
    pt, _ = ref.isotropic(law, P0)
    rows, end = ref.drained(law, pt, P0, eps_max, 1e-3)
    opts = AXI if oset.axisymmetric else DriverOptions(axisymmetric=True)
    mat = H3DMaterial(par, oset)
    return law, rows, end, mat, isotropic_then_drained(mat, P0, eps_max, 1e-3, options=opts)


@pytest.mark.parametrize("name, e0, eps_max", [
    ("axisym:16x16+sym", 0.70, 0.05),
    pytest.param("axisym:16x16+sym", 0.70, 0.12, marks=pytest.mark.slow),
    pytest.param("axisym:16x16+sym", 0.95, 0.12, marks=pytest.mark.slow),
    pytest.param("turned:8x8x8+sym", 0.80, 0.04, marks=pytest.mark.slow),
])
def test_material_point_agrees_with_the_independent_reference(name, e0, eps_max):
    """The package's drained run with ``turnover`` against the reference of
    ``tests/reference`` (written from the equations, sharing no code with the package):
    the same events in every step, q/p and e along the curve, the per-point weights and
    the buckled set at the end. Measured to 12 %: q/p within 2.3e-8 (dense) and 9.4e-9
    (loose), e within 3.7e-10 and 1.7e-10 (the Newton tolerance of the package's
    driver), the end weights (about 0.05) within 9e-12. The package with renewal_strain
    x 1.1 differs by 0.12 in q/p (median 0.004), with renewal_load x 0.9 by 0.10
    (0.003), with kt x 1.01 by 1.5e-3; each also in e and (but kt) in the events of
    about 50 steps."""
    law, rows, pt, mat, res = _reference_and_package(name, e0, eps_max)
    n = len(rows)
    assert n == round(eps_max / 1e-3) and len(res.eps_a) == n + 1
    assert np.abs(rows[:, 0] - res.eps_a[1:]).max() < 1e-12
    assert res.cuts.sum() == 0  # the reference has no cut-backs (they split a renewal)
    np.testing.assert_array_equal(rows[:, 3], res.events[1:])
    assert rows[:, 3].sum() > 10  # buckling happened, so the pool was regained
    assert np.abs(rows[:, 1] - res.q_over_p[1:]).max() < 1e-6
    assert np.abs(rows[:, 2] - res.e[1:]).max() < 1e-8
    meso = mat.meso_state(res.state)
    np.testing.assert_array_equal(meso["buckled_a"][0], pt.buckled)
    np.testing.assert_allclose(meso["weight"][0], np.where(pt.buckled, 0.0, pt.w), rtol=0,
                               atol=1e-9)
    w, alive, pool = weights_and_pool(mat, res.state)
    assert pool[0] > 0.0 and abs(pt.w[~pt.buckled].sum() + pool[0] - 1.0) < 1e-9


def test_loose_contracts_and_hardens_dense_peaks_and_dilates():
    """Without a critical state line among the inputs, a loose
    specimen contracts and hardens (no drained peak), a dense one peaks and dilates."""
    loose = isotropic_then_drained(material(params=KFS.with_overrides(e0=1.00)), P0, 0.25,
                                   1e-3, options=AXI)
    dense = isotropic_then_drained(material(), P0, 0.25, 1e-3, options=AXI)
    ql, qd = loose.q_over_p, dense.q_over_p
    assert ql[-1] >= ql.max() - 0.03  # no peak beyond the one-step drops of buckling
    assert loose.e[-1] < loose.e[0] - 0.005  # contracts
    i = int(np.argmax(qd))
    assert 0.03 < dense.eps_a[i] < 0.12 and qd[-1] < qd[i] - 0.1  # peaks and softens
    assert dense.e[-1] > dense.e[0] + 0.05  # dilates
    # the published law on the same parameters: the loose specimen collapses or softens
    published = isotropic_then_drained(
        material(params=KFS.with_overrides(e0=1.00, renewal="none")), P0, 0.25, 1e-3,
        options=DriverOptions(axisymmetric=True, stop_on_failure=True))
    assert published.q_over_p[-1] < ql[-1] - 0.3 or published.eps_a[-1] < 0.25 - 1e-9


def test_bad_renewal_parameters_name_the_value_and_range():
    with pytest.raises(ValueError, match=r"renewal = 'grow' is not allowed.*none, turnover"):
        KFS.with_overrides(renewal="grow")
    with pytest.raises(ValueError, match=r"renewal_strain = 0.0 is not allowed.*\(0, 1\]"):
        KFS.with_overrides(renewal_strain=0.0)
    with pytest.raises(ValueError, match=r"renewal_load = 1.5 is not allowed.*\[0, 1\]"):
        KFS.with_overrides(renewal_load=1.5)
    with pytest.raises(ValueError, match="needs buckling = 'meso'"):
        KFS.with_overrides(buckling="hexagon")
    assert math.isclose(alpha_of_void_ratio(0.53), math.radians(48.12), abs_tol=2e-4)


def test_calibration_fits_renewal_parameters_only_with_a_renewal():
    from h3d_fenicsx.point import calibrate as cal

    fit = cal.make_fit_parameters(["phi_g", "renewal_strain"], {}, KFS)
    assert [f.name for f in fit] == ["phi_g", "renewal_strain"] and fit[1].log
    assert fit[1].lower == 0.005 and fit[1].upper == 0.2
    with pytest.raises(cal.CalibrationError, match="renewal_strain: it acts only with a renewal"):
        cal.make_fit_parameters(["renewal_strain"], {}, KFS.with_overrides(renewal="none"))
    with pytest.raises(cal.CalibrationError, match="renewal cannot be fitted"):
        cal.parse_fit("renewal")


@pytest.mark.parametrize("args, message", [
    (["--params", "{tmp}/missing.toml"], "missing.toml"),
    (["--params", "{default}"], "renewal = 'none'"),
    (["--data", "{tmp}/nodata"], "nodata"),
    (["--no-lab", "--out", "/proc/forbidden/run"], "/proc/forbidden/run"),
])
def test_critical_state_demo_rejects_bad_input(args, message, tmp_path):
    import os
    import subprocess

    from h3d_fenicsx.law.parameters import default_parameters_path

    repo = Path(__file__).resolve().parents[1]
    args = [a.format(tmp=tmp_path, default=default_parameters_path()) for a in args]
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(repo), env.get("PYTHONPATH")) if p)
    out = subprocess.run([sys.executable, str(repo / "demos" / "critical_state.py"), *args],
                         capture_output=True, text=True, timeout=120, env=env)
    assert out.returncode == 2, out.stderr
    last = (out.stdout + out.stderr).strip().splitlines()[-1]
    assert message in last and "Traceback" not in out.stderr


def test_the_shipped_file_loads_by_name_where_the_package_is_installed(tmp_path):
    from h3d_fenicsx.law.parameters import default_parameters_path, shipped_parameters_path

    real = default_parameters_path().parent / "karlsruhe-fine-sand.toml"  # installed data
    ref = H3DParameters.from_toml(real)
    assert ref.renewal == "turnover" and ref.orientations == "turned:16x16x16+sym"
    for name in ("karlsruhe-fine-sand", "karlsruhe-fine-sand.toml",
                 str(tmp_path / "h3d_fenicsx" / "data" / "karlsruhe-fine-sand.toml")):
        assert H3DParameters.from_toml(name) == ref
    # another folder, or a name that is not shipped: the missing file is an error
    assert shipped_parameters_path(tmp_path / "karlsruhe-fine-sand.toml") is None
    with pytest.raises(FileNotFoundError, match="nope.toml"):
        H3DParameters.from_toml("nope.toml")
