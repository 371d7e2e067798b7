"""The volumetric mechanism ``rearrangement`` (rearrangement under compression, a
pressure-dependent renewal angle, gradual buckling): off by default, checked against the
independent reference of ``tests/reference``, its tangent against central differences,
frame invariance, the thresholds of the gradual weight, and the physics it is for
(compression partly irreversible in the oedometer, no one-step stress avalanche)."""

from __future__ import annotations

import numpy as np
import pytest
from reference import h3d_reference as ref
from tangent import central_differences

from h3d_fenicsx.law import layout as K
from h3d_fenicsx.law.h3d import H3DMaterial
from h3d_fenicsx.law.kernel_lanes import GRADUAL_SPREAD
from h3d_fenicsx.law.material import mandel_from_tensor, tensor_from_mandel
from h3d_fenicsx.law.orientations import OrientationSet, orientation_set
from h3d_fenicsx.law.parameters import H3DParameters
from h3d_fenicsx.point.driver import DriverOptions
from h3d_fenicsx.point.laboratory import isotropic_compression, isotropic_then_drained

pytestmark = pytest.mark.serial  # material-point tests: not again under MPI

R_G = 3.0e-4
#: The prototype's fit on the ten KFS triaxial and four oedometer tests
#: (prototypes/volumetric/README.md, row "ship").
VOL = H3DParameters(kn=3.371e8 * R_G, kt_over_kn=1.005, phi_g=29.73, e0=0.90, r_g=R_G,
                    renewal="turnover", renewal_strain=0.1122, renewal_load=1.0,
                    volumetric="rearrangement", rearrangement_strain=3.458,
                    critical_state_slope=0.008)
TURN = VOL.with_overrides(volumetric="none")
P0 = 200e3
AXI = DriverOptions(axisymmetric=True)


def reference_law(params: H3DParameters, oset: OrientationSet) -> ref.Law:
    return ref.Law(kn=params.kn, kt=params.kt, phi_g=params.phi_g, r_g=params.r_g,
                   e0=params.e0, rotations=oset.rotations, weights=oset.weights,
                   axisymmetric=oset.axisymmetric, renewal=True,
                   gamma_t=params.renewal_strain, chi=params.renewal_load,
                   rearrangement=params.volumetric == "rearrangement",
                   gamma_v=params.rearrangement_strain, lam=params.critical_state_slope)


def test_off_by_default_and_turnover_unchanged():
    """Without it the parameter dict, the state and the published law's numbers are
    today's (the regression net checks the numbers); with it one double more per point."""
    assert "volumetric" not in TURN.to_dict() and "rearrangement_strain" not in TURN.to_dict()
    assert VOL.to_dict()["volumetric"] == "rearrangement"
    oset = orientation_set("axisym:16x16+sym")
    k = oset.size
    assert H3DMaterial(TURN, oset).state_size == K.state_size(k, True)
    assert H3DMaterial(VOL, oset).state_size == K.state_size(k, True) + 1


@pytest.mark.parametrize("key, value, message", [
    ("volumetric", "hertz", r"volumetric = 'hertz' is not allowed: it must be one of none, "
     "rearrangement"),
    ("rearrangement_strain", 0.0, r"rearrangement_strain = 0.0 is not allowed: it must be in "
     r"\[0.1, 100\]"),
    ("critical_state_slope", -0.01, r"critical_state_slope = -0.01 is not allowed: it must be "
     r"in \[0, 0.2\]"),
    ("renewal", "none", r"volumetric = 'rearrangement' needs renewal = 'turnover', not 'none'"),
    ("substeps", 2, r"volumetric = 'rearrangement' needs substeps = 1, not 2"),
])
def test_bad_volumetric_parameters_name_the_value_and_range(key, value, message):
    with pytest.raises(ValueError, match=message):
        VOL.with_overrides(**{key: value})


def test_sub_steps_are_refused_at_update():
    mat = H3DMaterial(VOL, orientation_set("axisym:4x4"), n_substeps=2)
    s = mat.initial_state(1)
    with pytest.raises(ValueError, match="n_substeps = 2 is not allowed with volumetric"):
        mat.update(np.full((1, 6), 0.0) + [-1e-4, -1e-4, -1e-4, 0, 0, 0], s, np.zeros((1, 6)),
                   None, np.empty_like(s))


@pytest.mark.parametrize("e0, eps_max", [
    (0.95, 0.04),
    pytest.param(0.75, 0.08, marks=pytest.mark.slow),
    pytest.param(0.95, 0.12, marks=pytest.mark.slow),
])
def test_material_point_agrees_with_the_independent_reference(e0, eps_max):
    """Isotropic compression to 200 kPa (rearrangement acts in every step) then drained
    compression, package against the reference written from the mechanism's equations:
    the same events in every step, q/p, e, the weights and the buckled set."""
    par = VOL.with_overrides(e0=e0)
    oset = orientation_set("axisym:16x16+sym")
    law = reference_law(par, oset)
    pt, es = ref.isotropic(law, P0)
    mat = H3DMaterial(par, oset)
    iso = isotropic_compression(mat, P0, options=AXI)
    # rearrangement compresses the loose point more than turnover alone
    e_turn = isotropic_compression(H3DMaterial(TURN.with_overrides(e0=e0), oset), P0,
                                   options=AXI).e[-1]
    assert iso.e[-1] < e_turn - 0.002
    assert np.abs(np.array(es) - iso.e[1:]).max() < 1e-9
    rows, end = ref.drained(law, pt, P0, eps_max, 1e-3)
    res = isotropic_then_drained(mat, P0, eps_max, 1e-3, options=AXI)
    assert res.cuts.sum() == 0
    np.testing.assert_array_equal(rows[:, 3], res.events[1:])
    assert rows[:, 3].sum() > 5
    assert np.abs(rows[:, 1] - res.q_over_p[1:]).max() < 1e-6
    assert np.abs(rows[:, 2] - res.e[1:]).max() < 1e-8
    meso = mat.meso_state(res.state)
    np.testing.assert_array_equal(meso["buckled_a"][0], end.buckled)
    np.testing.assert_allclose(meso["weight"][0], np.where(end.buckled, 0.0, end.w), rtol=0,
                               atol=1e-9)
    k = oset.size
    assert res.state[0, K.overlap_offset(k)] == pytest.approx(end.overlap_r, rel=1e-8)


def _sheared(params, name="turned:6x6x8", steps=40, de=(-4e-4, 1.5e-4, 1.5e-4, 0, 0, 0)):
    """Isotropic compression to 200 kPa then ``steps`` sheared steps, each committed and
    renewed (the package's event loop without the restoring rounds)."""
    mat = H3DMaterial(params.with_overrides(orientations=name), orientation_set(name))
    s = isotropic_compression(mat, P0).state
    for _ in range(steps):
        s1, st = np.empty_like(s), np.zeros((1, 6))
        mat.update(np.array([de], dtype=float), s, st, None, s1)
        mat.commit_events(s1)
        mat.commit_renewal(s1)
        s = s1
    return mat, s


def _fading(mat, state):
    """The gradual weights S(x) of the living meso-structures of point 0."""
    m = mat.meso_state(state)
    dmin = np.min([mat._two_r - m[d][0] for d in ("d1", "d2", "d3", "d4")], axis=0)
    x = dmin / (GRADUAL_SPREAD * state[0, K.overlap_offset(mat.orientations.size)])
    return np.clip(x, 0.0, 1.0)[~m["buckled_a"][0]]


def test_tangent_against_central_differences_with_fading_weights():
    """The consistent tangent with gradual buckling (the weights' derivative through the
    weakest contact) against central differences, in loading (sliding) and unloading
    (elastic) steps from a sheared, renewed state in which meso-structures are fading."""
    mat, s = _sheared(VOL.with_overrides(e0=0.95))
    x = _fading(mat, s)
    assert ((x > 0.0) & (x < 1.0)).sum() >= 10  # the derivative of S is exercised
    de = np.array([-2e-4, 0.6e-4, 0.7e-4, 1e-6, 0.0, -2e-6])
    sliding = []
    for d in (de, -0.1 * de, 0.02 * de):
        st, tg, s1 = np.zeros((1, 6)), np.zeros((1, 6, 6)), np.empty_like(s)
        mat.update(d[None, :].copy(), s, st, tg, s1)
        sliding.append(mat.quantities(s1)["sliding_fraction"][0])
        assert mat.pending_events(s1)[0] == 0  # no regime change of the events within +-h
        h = 1e-8
        fd = central_differences(mat, s, d, h)
        err = np.abs(tg[0] - fd).max() / np.abs(tg[0]).max()
        assert err < 1e-7, err  # measured 4e-9-1e-8; without the weights' derivative 1.15
    assert sliding[0] > 0.1 and sliding[1] < 0.01  # loading slides, unloading hardly


def test_stress_of_the_end_state_is_the_step_stress_to_the_bit():
    mat, s = _sheared(VOL.with_overrides(e0=0.95), steps=30)
    assert ((_fading(mat, s) > 0.0) & (_fading(mat, s) < 1.0)).any()
    st, s1 = np.zeros((1, 6)), np.empty_like(s)
    mat.update(np.array([[-3e-4, 1e-4, 1.2e-4, 2e-5, 0, 0]]), s, st, None, s1)
    assert np.array_equal(mat.stress_of(s1), st)


def test_frame_invariance():
    """A set and its rotated image under a strain history and its rotated image: the
    stresses are rotated images to round-off (rearrangement and gradual weights act)."""
    base = orientation_set("turned:6x6x8")
    q, _ = np.linalg.qr(np.random.default_rng(7).standard_normal((3, 3)))
    q *= np.sign(np.linalg.det(q))
    turned = OrientationSet("rotated", base.rotations @ q.T, base.weights)
    par = VOL.with_overrides(orientations="turned:6x6x8", e0=0.95)
    ma, mb = H3DMaterial(par, base), H3DMaterial(par, turned)
    sa, sb = isotropic_compression(ma, P0).state, isotropic_compression(mb, P0).state
    de = np.array([-4e-4, 1.0e-4, 0.5e-4, 5e-5, -3e-5, 2e-5])
    dq = mandel_from_tensor(q @ tensor_from_mandel(de) @ q.T)
    for i in range(30):
        out = []
        for m, s, d in ((ma, sa, de), (mb, sb, dq)):
            st, s1 = np.zeros((1, 6)), np.empty_like(s)
            m.update(d[None, :].copy(), s, st, None, s1)
            m.commit_events(s1)
            m.commit_renewal(s1)
            s[:] = s1
            out.append(st[0])
        rotated = mandel_from_tensor(q @ tensor_from_mandel(out[0]) @ q.T)
        assert np.abs(out[1] - rotated).max() < 1e-9 * np.abs(out[0]).max(), i
    assert ((_fading(ma, sa) > 0.0) & (_fading(ma, sa) < 1.0)).any()
    np.testing.assert_allclose(sb[0, K.overlap_offset(base.size)],
                               sa[0, K.overlap_offset(base.size)], rtol=1e-9)


def test_gradual_weight_at_its_thresholds():
    """Meso-structure 0 of an isotropically compressed point: its share of the stress
    (the stress minus that with its weight zeroed) is S(x) = 3x^2 - 2x^3 times its whole
    share, x = its weakest overlap / (rho delta_r): all of it at x >= 1, S(x) between,
    nothing at zero overlap (contact 1 exactly touching), and all of it before the
    first renewal (delta_r = 0)."""
    oset = orientation_set("axisym:4x4")
    mat = H3DMaterial(VOL.with_overrides(orientations="axisym:4x4"), oset)
    s = isotropic_compression(mat, P0, options=AXI).state
    k = oset.size
    o, w0 = K.overlap_offset(k), K.weights_offset(k)
    assert s[0, o] > 0.0

    def share(t):
        z = t.copy()
        z[0, w0] = 0.0
        return mat.stress_of(t)[0] - mat.stress_of(z)[0]

    unfaded = s.copy()
    unfaded[0, o] = 0.0
    whole = share(unfaded)
    assert np.abs(whole).max() > 1e-3 * P0
    m = mat.meso_state(s)
    dmin = min(mat._two_r - m[d][0, 0] for d in ("d1", "d2", "d3", "d4"))
    for x in (0.1, 0.5, 0.9, 1.0, 3.0):
        t = s.copy()
        t[0, o] = dmin / (GRADUAL_SPREAD * x)
        xx = min(x, 1.0)
        np.testing.assert_allclose(share(t), xx * xx * (3.0 - 2.0 * xx) * whole, rtol=0,
                                   atol=1e-12 * P0)
    touching = s.copy()
    K.field(touching, k, K.D1)[0, 0] = mat._two_r
    assert np.array_equal(share(touching), np.zeros(6))
    touching[0, o] = 0.0
    assert np.abs(share(touching)).max() > 1e-3 * P0



def test_isotropic_compression_stays_isotropic_and_does_not_depend_on_the_set():
    """Isotropy: with rearrangement acting in every step, isotropic compression to 200 kPa
    gives an isotropic stress (deviator measured below 5e-14 p) and the same void ratio
    with two different general sets (measured equal to 6e-15), more compaction than
    turnover alone (0.936 against 0.946 from e0 0.95)."""
    es = []
    for name in ("turned:6x6x8", "turned:16x16x16+sym"):
        mat = H3DMaterial(VOL.with_overrides(orientations=name, e0=0.95), orientation_set(name))
        res = isotropic_compression(mat, P0)
        sig = mat.stress_of(res.state)[0]
        p = sig[:3].mean()
        assert abs(p + P0) < 1e-6 * P0  # tension positive
        assert np.abs(sig[:3] - p).max() < 1e-12 * P0 and np.abs(sig[3:]).max() < 1e-12 * P0
        es.append(res.e[-1])
    assert abs(es[0] - es[1]) < 1e-12
    turn = isotropic_compression(H3DMaterial(TURN.with_overrides(
        orientations="turned:6x6x8", e0=0.95), orientation_set("turned:6x6x8")), P0).e[-1]
    assert es[0] < turn - 0.005
