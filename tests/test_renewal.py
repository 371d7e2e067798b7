"""Renewal ``turnover`` (issue 11): what is regained, checked by physics and numbers.

The published law (``renewal = "none"``) must be untouched; with ``turnover`` the weights
stay positive and sum to one with the pool, nothing is regained under isotropic
increments, the rule is frame invariant, the tangent within a step is exact with the
per-point weights, and the material point agrees with the independent prototype of
``prototypes/critical_state`` (an in-step implementation of the same mechanism).
"""

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from h3d_fenicsx.law import kernel as K
from h3d_fenicsx.law.h3d import H3DMaterial
from h3d_fenicsx.law.material import mandel_from_tensor, tensor_from_mandel
from h3d_fenicsx.law.orientations import OrientationSet, orientation_set
from h3d_fenicsx.law.parameters import H3DParameters
from h3d_fenicsx.point.driver import DriverOptions
from h3d_fenicsx.point.laboratory import isotropic_compression, isotropic_then_drained

pytestmark = pytest.mark.serial  # material-point tests: not again under MPI

# The prototype's fit of the ten KFS tests (prototypes/critical_state/README.md), r_g of
# the package: only kn / r_g matters.
R_G = 3.0e-4
KFS = H3DParameters(kn=1.858e8 * R_G, kt_over_kn=0.893, phi_g=29.12, e0=0.70, r_g=R_G,
                    renewal="turnover", renewal_strain=0.0367, renewal_load=1.0)
P0 = 200e3
AXI = DriverOptions(axisymmetric=True)


def material(name="axisym:16x16+sym", params=KFS, **kw):
    return H3DMaterial(params, orientation_set(name), **kw)


def weights_and_pool(mat, state):
    k = mat.orientations.size
    w = state[:, K.NX + K.NF * k:K.NX + K.NF * k + k]
    alive = (mat._meso(state)[..., K.ST].astype(np.int64) & K.BUCKLED_A) == 0
    return w, alive, 1.0 - np.where(alive, w, 0.0).sum(axis=1)


def test_published_law_has_no_renewal_block_and_is_never_touched():
    par = KFS.with_overrides(renewal="none")
    assert "renewal" not in par.to_dict() and "renewal_strain" not in par.to_dict()
    mat = material(params=par)
    assert mat.state_size == K.NX + K.NF * mat.orientations.size and not mat.renews
    # with the renewal: one weight per meso-structure and the strain of the last renewal
    k = mat.orientations.size
    assert material().state_size == K.NX + (K.NF + 1) * k + 6  # issue 11: <= 2 more per meso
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
    s[0, K.NX + K.ST] = float(K.BUCKLED_A | K.BUCKLED_B)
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
        fd = np.zeros((6, 6))
        for c in range(6):
            out = []
            for sign in (1.0, -1.0):
                dd = d.copy()
                dd[c] += sign * h
                sp, s2 = np.zeros((1, 6)), np.empty_like(s)
                mat.update(dd[None, :], s, sp, None, s2)
                out.append(sp[0])
            fd[:, c] = (out[0] - out[1]) / (2 * h)
        assert np.abs(tg[0] - fd).max() < 1e-7 * np.abs(tg[0]).max()
    assert mat.quantities(s1)["sliding_fraction"][0] == 0.0  # the last one was elastic


def _prototype_curve(e0, eps_max, d_eps):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "prototypes" / "critical_state"))
    from point import Law, drained_from_model_e0

    law = Law(kn_over_r_g=KFS.kn_over_r_g, kt_over_kn=KFS.kt_over_kn, phi_g=KFS.phi_g,
              mech="turnover", p1=KFS.renewal_strain, p2=KFS.renewal_load).build()
    return drained_from_model_e0(law, e0, P0, eps_max, d_eps)


def _running_median(x, n=11):
    return np.median(np.lib.stride_tricks.sliding_window_view(x, n), axis=1)


@pytest.mark.parametrize("e0", [0.70, 0.95])
def test_material_point_agrees_with_the_independent_prototype(e0):
    """The prototype mixes the newcomers inside the step, the package commits them after
    it (then re-equilibrates): the two splits differ at first order in the increment.
    Measured at 1e-3 to 12 %: median |q/p difference| 0.011-0.013, after a running median
    of 11 steps at most 0.016 (dense) and 0.048 (loose: its one-step drops after
    buckling cascades fall on other steps), e within 6e-4 and 3.2e-3."""
    proto = _prototype_curve(e0, 0.12, 1e-3)
    res = isotropic_then_drained(material(params=KFS.with_overrides(e0=e0)), P0, 0.12, 1e-3,
                                 options=AXI)
    n = len(proto)
    assert len(res.eps_a) == n + 1 and np.abs(proto[:, 0] - res.eps_a[1:]).max() < 1e-12
    a, b = proto[:, 1], res.q_over_p[1:]
    assert np.median(np.abs(a - b)) < 0.02
    assert np.abs(_running_median(a) - _running_median(b)).max() < 0.06
    assert np.abs(proto[:, 2] - res.e[1:]).max() < 0.004


def test_loose_contracts_and_hardens_dense_peaks_and_dilates():
    """Issue 11, item 2: without a critical state line among the inputs, a loose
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
    assert math.isclose(K.alpha_of_void_ratio(0.53), math.radians(48.12), abs_tol=2e-4)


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
