"""Per-point initial void ratio at the level of the law.

A batch of points with different e0 must give, point by point, exactly what a material
whose parameters carry that e0 gives: the per-point reference (alpha0, V_d12(alpha0))
lives in the state, the rest of the law is unchanged.
"""

from __future__ import annotations

import numpy as np
import pytest

from h3d_fenicsx.law import layout as K
from h3d_fenicsx.law.h3d import H3DMaterial
from h3d_fenicsx.law.orientations import orientation_set
from h3d_fenicsx.law.parameters import E0_MAX, E0_MIN, H3DParameters, e0_to_alpha0

PAR = H3DParameters(kn=1.5e5, kt_over_kn=0.5, phi_g=27.0, e0=0.53, r_g=3.0e-4)
SET = "turned:6x6x8"


def _path(mat, s, n_steps, tangent=True):
    """Isotropic compression then drained-like shear; returns stresses, tangents, state."""
    out = []
    for i in range(n_steps):
        de = np.array([-2e-4, 0.8e-4, 0.7e-4, 0.3e-4, 0.0, 0.1e-4]) if i >= 5 else \
            -1e-4 * np.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0])
        de = np.ascontiguousarray(np.broadcast_to(de, (s.shape[0], 6)))
        st, s1 = np.zeros((s.shape[0], 6)), np.empty_like(s)
        tg = np.zeros((s.shape[0], 6, 6)) if tangent else None
        mat.update(de, s, st, tg, s1)
        mat.commit_events(s1)
        out.append((st, tg))
        s = s1
    return out, s


def test_uniform_field_is_the_published_law_bit_for_bit():
    mat = H3DMaterial(PAR, orientation_set(SET))
    a = mat.initial_state(3)
    b = mat.initial_state(3, e0=np.full(3, PAR.e0))
    np.testing.assert_array_equal(a, b)
    assert np.all(a[:, K.E0] == PAR.e0) and np.all(a[:, K.V0] == PAR.meso_volume0)


def test_each_point_behaves_as_a_material_with_its_own_e0():
    e0s = np.array([0.45, 0.53, 0.75, 0.95])
    mat = H3DMaterial(PAR, orientation_set(SET))
    field_run, s_field = _path(mat, mat.initial_state(len(e0s), e0=e0s), 40)
    for i, e0 in enumerate(e0s):
        own = H3DMaterial(PAR.with_overrides(e0=float(e0)), orientation_set(SET))
        own_run, s_own = _path(own, own.initial_state(1), 40)
        for (st_f, tg_f), (st_o, tg_o) in zip(field_run, own_run, strict=True):
            np.testing.assert_array_equal(st_f[i], st_o[0])
            np.testing.assert_array_equal(tg_f[i], tg_o[0])
        np.testing.assert_array_equal(s_field[i], s_own[0])
        q = mat.quantities(s_field)
        np.testing.assert_allclose(q["void_ratio"][i], own.quantities(s_own)["void_ratio"][0],
                                   rtol=0, atol=0)
    # physics: looser points carry less stress for the same strain and open wider angles
    p = -field_run[4][0][:, :3].mean(axis=1)
    assert np.all(np.diff(p) < 0)
    alpha = mat.quantities(mat.initial_state(len(e0s), e0=e0s))["mean_alpha_a"]
    np.testing.assert_allclose(alpha, [e0_to_alpha0(v) for v in e0s], rtol=1e-12)


def test_initial_void_ratio_is_reported():
    e0s = np.array([0.5, 0.9])
    mat = H3DMaterial(PAR, orientation_set(SET))
    s = mat.initial_state(2, e0=e0s)
    np.testing.assert_array_equal(mat.initial_void_ratio(s), e0s)
    np.testing.assert_allclose(mat.quantities(s)["void_ratio"], e0s, rtol=1e-15)


@pytest.mark.parametrize("bad", [E0_MIN - 1e-3, E0_MAX + 1e-3, np.nan])
def test_e0_outside_the_domain_names_the_point_and_the_value(bad):
    mat = H3DMaterial(PAR, orientation_set(SET))
    e0s = np.array([0.6, 0.7, bad, 0.8])
    with pytest.raises(ValueError, match=r"at point 2 is not allowed: it must be in \[0\.40509"):
        mat.initial_state(4, e0=e0s)
    with pytest.raises(ValueError, match="one per point"):
        mat.initial_state(3, e0=e0s)


def test_batched_preload_equals_the_single_point_driver(monkeypatch):
    from h3d_fenicsx.point import batch

    mat = H3DMaterial(PAR, orientation_set(SET))
    e0s = np.array([0.75, 0.45, 0.6, 0.75, 0.95])
    by_driver = batch.isotropic_states(mat, e0s, 200e3)
    monkeypatch.setattr(batch, "DRIVER_LIMIT", 0)
    batched = batch.isotropic_states(mat, e0s, 200e3)
    # equal e0, equal state; both at the isotropic 200 kPa
    np.testing.assert_array_equal(batched[0], batched[3])
    for s in (by_driver, batched):
        sig = mat.stress_of(s)
        np.testing.assert_allclose(sig[:, :3], -200e3, rtol=1e-8)
        np.testing.assert_allclose(sig[:, 3:], 0.0, atol=1e-8 * 200e3)
    # the two paths reach the same state (to the driver's tolerance)
    q1, q2 = mat.quantities(by_driver), mat.quantities(batched)
    np.testing.assert_allclose(q2["void_ratio"], q1["void_ratio"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(batched[:, 1:7], by_driver[:, 1:7], rtol=0, atol=1e-10)
    # looser points compress more
    ev = -q2["volumetric_strain"]
    assert ev[4] > ev[0] > ev[2] > ev[1] > 0
    # the single-point driver path is the homogeneous specimen's preload, bit for bit
    from h3d_fenicsx.point.laboratory import isotropic_compression

    own = H3DMaterial(PAR.with_overrides(e0=0.6), orientation_set(SET))
    np.testing.assert_array_equal(by_driver[2], isotropic_compression(own, 200e3, 20).state[0])
