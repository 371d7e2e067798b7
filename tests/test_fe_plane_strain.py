"""Plane strain: the 2D specimen with the 3D law against the material point and elasticity."""

import numpy as np
import pytest
from conftest import require

dolfinx = require("dolfinx")

from mpi4py import MPI  # noqa: E402

from h3d_fenicsx.fem.biaxial import BiaxialSettings, BiaxialSpecimen, run_biaxial  # noqa: E402
from h3d_fenicsx.law.elastic import LinearElastic  # noqa: E402
from h3d_fenicsx.law.h3d import H3DMaterial  # noqa: E402
from h3d_fenicsx.law.parameters import default_parameters  # noqa: E402
from h3d_fenicsx.point import laboratory  # noqa: E402
from h3d_fenicsx.point.plane_strain import plane_strain_biaxial  # noqa: E402

P0 = 200e3
#: A coarse set (775 meso-structures): cheap, and its buckling events come in bursts,
#: which is what the step-for-step comparison of the event loop needs.
ORIENTATIONS = "turned:8x8x8+sym"
E, NU = 40e6, 0.25


def _material():
    return H3DMaterial(default_parameters().with_overrides(orientations=ORIENTATIONS,
                                                           substeps=1))


@pytest.fixture(scope="module")
def material_point():
    """Isotropic compression to p0, then plane-strain biaxial compression along x2."""
    m = _material()
    iso = laboratory.isotropic_compression(m, P0, 20, axis="x2")
    res = plane_strain_biaxial(m, iso.state, 0.02, 1e-3, P0, strain=iso.end_strain)
    res.iso_state = iso.state
    return res


def _settings(**kw):
    base = dict(nx=2, ny=3, final_axial_strain=0.02, axial_step=1e-3, step_growth=1.0)
    base.update(kw)
    return BiaxialSettings(**base)


#: A second-gradient modulus of the order that regularises a band of a few mm in this
#: specimen (D ~ E l^2 with E ~ 1e8 Pa, l ~ 2 mm); any D > 0 must leave the homogeneous
#: solution as it is (v = grad u, lambda = 0).
D_REG = 500.0


@pytest.mark.parametrize("D, cell", [(0.0, "triangle"), (D_REG, "triangle"),
                                     (D_REG, "quadrilateral")],
                         ids=["plain", "second_gradient", "second_gradient_quads"])
def test_homogeneous_plane_strain_equals_material_point(comm, material_point, D, cell):
    mp = material_point
    quadrature = 4 if cell == "quadrilateral" else 2  # full integration of Q2 / P2
    fe, spec, stepper = run_biaxial(comm, _settings(D=D, cell=cell, quadrature_degree=quadrature),
                                    _material(), mp.iso_state)
    n_points = comm.allreduce(spec.operator.n_owned_points)
    assert stepper.n_failures == 0 and mp.cuts.sum() == 0
    np.testing.assert_allclose(fe["eps_a"], mp.eps_a, atol=1e-12)
    q_mp = mp.meta["q_biaxial"]
    scale = np.abs(q_mp).max()
    # Both solves converge to about 1e-8 (Newton tolerances); 1e-6 leaves room for
    # round-off while any real difference shows (as in the triaxial comparison).
    assert np.abs(fe["q"] - q_mp).max() <= 1e-6 * scale
    assert np.abs(fe["eps_v"] - mp.eps_v).max() <= 1e-6
    # sigma_33, the stress out of the plane, is the material point's.
    assert np.abs(fe["sigma_zz_avg"] - mp.stress[:, 2]).max() <= 1e-6 * scale
    assert np.abs(fe["avg_void_ratio"] - mp.e).max() <= 1e-6
    # The lateral stress is p0 everywhere, the in-plane shear stress zero.
    np.testing.assert_allclose(fe["sigma_r_avg"], P0, rtol=1e-6)
    assert np.abs(fe["tau_xy_avg"]).max() <= 1e-6 * scale
    # Events: the same steps, the same number at every point.
    assert mp.events.sum() > 0
    np.testing.assert_array_equal(fe["events"], n_points * mp.events)
    # The platen reaction is the average axial stress (homogeneous specimen).
    assert np.abs(fe["q"] - (fe["sigma_a_avg"] - fe["sigma_r_avg"])).max() <= 1e-6 * scale
    # Unknowns on the 2 x 3 rectangle (12 vertices; 12 triangles and 35 P2 nodes, or
    # 6 quadrilaterals and 35 Q2 nodes).
    if D == 0:
        assert spec.counts == {"u": 2 * 35, "total": 70}
    elif cell == "triangle":  # u P2 (2 per node), v P1 (4 per vertex), lambda DG0 (4 per cell)
        assert spec.counts == {"u": 70, "v": 48, "lambda": 48, "total": 166}
    else:
        assert spec.counts == {"u": 70, "v": 48, "lambda": 24, "total": 142}
    if D > 0:
        lam = spec.w.sub(2).collapse().x.array
        assert np.abs(lam).max(initial=0.0) <= 1e-8 * P0  # lambda = 0: homogeneous state


@pytest.mark.skipif(MPI.COMM_WORLD.size == 1, reason="mpi: compares 1 rank with the MPI run")
@pytest.mark.parametrize("D", [0.0, D_REG], ids=["plain", "second_gradient"])
def test_one_rank_and_two_ranks_agree(comm, material_point, D):
    mp = material_point
    settings = _settings(final_axial_strain=0.01, D=D)
    par, _, _ = run_biaxial(comm, settings, _material(), mp.iso_state)
    ser, _, _ = run_biaxial(MPI.COMM_SELF, settings, _material(), mp.iso_state)
    assert par["events"].sum() > 0
    for key in ("d_eps_a", "newton_iterations", "events", "event_rounds", "attempts"):
        np.testing.assert_array_equal(par[key], ser[key], err_msg=key)
    for key, floor in (("q", P0), ("p", P0), ("eps_v", 1e-4), ("sigma_zz_avg", P0),
                       ("avg_void_ratio", 1.0)):
        np.testing.assert_allclose(par[key], ser[key], rtol=1e-8, atol=1e-8 * floor,
                                   err_msg=key)


@pytest.mark.parametrize("lateral", ["traction", "roller"])
def test_elastic_plane_strain_is_exact(comm, lateral):
    # Linear elasticity under plane strain with sigma_11 = -p0 held: the axial stiffness is
    # E / (1 - nu^2), the lateral strain -nu / (1 - nu) of the axial one, and
    # d sigma_33 = nu d sigma_22 (Hooke's law with eps_33 = 0).
    p0 = 150e3
    law = LinearElastic(E, NU)
    state = law.initial_state(1)
    state[0, :3] = -p0  # isotropic, in equilibrium with p0 on every face
    settings = _settings(confining_pressure=p0, final_axial_strain=0.004, lateral=lateral,
                         degree=1, quadrature_degree=1)
    fe, _, _ = run_biaxial(comm, settings, law, state)
    ea = fe["eps_a"][1:]
    assert len(ea) == 4 and np.isclose(ea[-1], 0.004)
    np.testing.assert_allclose(fe["q"][1:], E / (1 - NU**2) * ea, rtol=1e-8)
    np.testing.assert_allclose(fe["eps_v"][1:], (1 - NU / (1 - NU)) * ea, rtol=1e-8)
    np.testing.assert_allclose(fe["sigma_zz_avg"][1:], p0 + NU * fe["q"][1:], rtol=1e-8)


def test_bad_inputs_name_the_value(comm):
    with pytest.raises(ValueError, match="D = -1.0"):
        _settings(D=-1.0).validate()
    with pytest.raises(ValueError, match="p0 = 0.0"):
        _settings(confining_pressure=0.0).validate()
    cube = dolfinx.mesh.create_unit_cube(comm, 1, 1, 1)
    with pytest.raises(ValueError, match="2D mesh, got dimension 3"):
        BiaxialSpecimen(comm, _settings(), LinearElastic(E, NU), mesh=cube)
