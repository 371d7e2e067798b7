"""The material-point plane-strain control and the pre-sheared (weaker) state."""

import numpy as np

from h3d_fenicsx.law.elastic import LinearElastic
from h3d_fenicsx.law.h3d import H3DMaterial
from h3d_fenicsx.law.parameters import default_parameters
from h3d_fenicsx.point import laboratory
from h3d_fenicsx.point.plane_strain import plane_strain_biaxial, presheared_state

E, NU, P0 = 40e6, 0.25, 150e3


def test_elastic_plane_strain_is_hookes_law():
    # eps_33 = 0 and sigma_11 = -p0 held: d sigma_22 = E / (1 - nu^2) d eps_22,
    # d eps_11 = -nu / (1 - nu) d eps_22, d sigma_33 = nu d sigma_22 (compression +).
    law = LinearElastic(E, NU)
    state = law.initial_state(1)
    state[0, :3] = -P0
    res = plane_strain_biaxial(law, state, 0.004, 1e-3, P0)
    ea = res.eps_a
    np.testing.assert_allclose(res.meta["q_biaxial"], E / (1 - NU**2) * ea, rtol=1e-8,
                               atol=1e-8 * P0)
    np.testing.assert_allclose(res.eps_v, (1 - NU / (1 - NU)) * ea, atol=1e-12)
    np.testing.assert_allclose(res.stress[:, 2], P0 + NU * res.meta["q_biaxial"], rtol=1e-8)
    np.testing.assert_allclose(res.strain[:, 2:5], 0.0, atol=1e-15)  # out of the plane
    np.testing.assert_allclose(res.stress[:, 0], P0, rtol=1e-8)


def test_presheared_state_is_isotropic_and_weaker():
    m = H3DMaterial(default_parameters().with_overrides(orientations="turned:8x8x8+sym",
                                                        substeps=1))
    iso = laboratory.isotropic_compression(m, 200e3, 20, axis="x2")
    weak = presheared_state(m, iso.state, 200e3, 1e-3, strain=iso.end_strain)
    # The same isotropic stress (so a zone of it is in equilibrium in the specimen) ...
    sigma = m.stress_of(weak)[0]
    np.testing.assert_allclose(sigma[:3], -200e3, rtol=1e-7)
    assert np.abs(sigma[3:]).max() <= 1e-7 * 200e3
    # ... with meso-structures lost for good, hence a lower peak in plane strain.
    assert m.quantities(weak)["buckled_fraction"][0] > 0.05
    q_dense = plane_strain_biaxial(m, iso.state, 0.04, 2e-3, 200e3).meta["q_biaxial"]
    q_weak = plane_strain_biaxial(m, weak, 0.04, 2e-3, 200e3).meta["q_biaxial"]
    assert q_weak.max() < 0.9 * q_dense.max()
