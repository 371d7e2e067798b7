"""The initial void ratio as a field in the FE model."""

import numpy as np
import pytest
from conftest import require

dolfinx = require("dolfinx")

from mpi4py import MPI  # noqa: E402

from h3d_fenicsx.fem.biaxial import BiaxialSettings, BiaxialSpecimen, run_biaxial  # noqa: E402
from h3d_fenicsx.fem.initial_state import field_values, preloaded_states  # noqa: E402
from h3d_fenicsx.fem.void_ratio_field import Disc, GaussianRandomField, Uniform  # noqa: E402
from h3d_fenicsx.law.h3d import H3DMaterial  # noqa: E402
from h3d_fenicsx.law.parameters import default_parameters  # noqa: E402
from h3d_fenicsx.point import laboratory  # noqa: E402

P0 = 200e3


def _material():
    return H3DMaterial(default_parameters().with_overrides(orientations="turned:6x6x8",
                                                           substeps=1))


def _specimen(comm, nx=4):
    return BiaxialSpecimen(comm, BiaxialSettings(nx=nx, ny=2 * nx), _material())


def test_points_carry_the_field_at_their_own_coordinates(comm):
    # the values follow the points: a disc zone holds exactly the points within it, and
    # the coordinates are those of the quadrature points (inside their own cells)
    spec = _specimen(comm)
    op = spec.operator
    x = op.point_coordinates()
    e0 = field_values(op, Disc((0.01, 0.05), 0.012, 0.6, 0.53))
    inside = np.hypot(x[:, 0] - 0.01, x[:, 1] - 0.05) <= 0.012
    np.testing.assert_array_equal(e0, np.where(inside, 0.6, 0.53))
    assert comm.allreduce(int(inside.sum())) > 0
    # each point lies in its cell: the cell midpoints repeated are within a cell size
    mid = dolfinx.mesh.compute_midpoints(spec.mesh, 2, np.arange(len(x) // op.points_per_cell,
                                                                 dtype=np.int32))
    dist = np.linalg.norm(np.repeat(mid, op.points_per_cell, axis=0)[:, :2] - x[:, :2], axis=1)
    assert dist.max() < 0.05 / 4


def test_random_field_is_the_same_on_any_number_of_ranks(comm):
    # the same (coordinates, e0) pairs whatever the partition: gather and sort both
    field = GaussianRandomField(0.6, 0.02, 0.01, seed=3)

    def pairs(c):
        op = _specimen(c).operator
        n = op.n_owned_points
        data = np.column_stack([op.point_coordinates()[:n, :2], field_values(op, field)[:n]])
        data = np.concatenate(c.allgather(data))
        return data[np.lexsort((data[:, 1], data[:, 0]))]

    np.testing.assert_array_equal(pairs(comm), pairs(MPI.COMM_SELF))


def test_uniform_field_gives_the_homogeneous_preload_bit_for_bit(comm):
    spec = _specimen(comm, nx=2)
    mat = spec.material
    states = preloaded_states(spec.operator, Uniform(mat.params.e0), P0)
    iso = laboratory.isotropic_compression(mat, P0, 20, axis="x2").state
    np.testing.assert_array_equal(states, np.repeat(iso, len(states), axis=0))


def test_a_looser_zone_is_in_equilibrium_and_softens_the_specimen(comm):
    # The loose points compress more at the same stress: the start is in equilibrium
    # (start_from checks it), and the looser specimen carries less at the same strain.
    settings = BiaxialSettings(nx=2, ny=4, final_axial_strain=0.004, axial_step=1e-3,
                               step_growth=1.0)
    out = {}
    for name, field in (("dense", Uniform(0.53)), ("loose", Disc((0.0, 0.05), 0.03, 0.63,
                                                                 0.53))):
        hist, spec, _ = run_biaxial(comm, settings, _material(),
                                    lambda s, f=field: preloaded_states(s.operator, f, P0))
        out[name] = hist
        assert abs(hist["q"][0]) < 1e-6 * P0  # the preload is isotropic and balanced
    assert np.all(out["loose"]["q"][1:] < out["dense"]["q"][1:])
    assert out["loose"]["avg_void_ratio"][0] > out["dense"]["avg_void_ratio"][0] + 0.01


def test_a_field_outside_the_domain_is_an_error_on_every_rank(comm):
    spec = _specimen(comm, nx=2)
    with pytest.raises(ValueError, match=r"at the point \(.*\) mm is not allowed"):
        preloaded_states(spec.operator, Disc((0.0, 0.0), 0.01, 1.3, 0.53), P0)


def _two_zone_rectangle(path, comm):
    """A gmsh mesh of [0, 50] x [0, 100] mm: physical surface 1 below y = 50 mm, 2 above."""
    if comm.rank == 0:
        import gmsh

        gmsh.initialize()
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("zones")
        low = gmsh.model.occ.addRectangle(0, 0, 0, 0.05, 0.05)
        high = gmsh.model.occ.addRectangle(0, 0.05, 0, 0.05, 0.05)
        gmsh.model.occ.fragment([(2, low)], [(2, high)])
        gmsh.model.occ.synchronize()
        for tag, (x, y) in ((1, (0.025, 0.025)), (2, (0.025, 0.075))):
            s = [e for d, e in gmsh.model.getEntities(2)
                 if np.allclose(gmsh.model.occ.getCenterOfMass(2, e)[:2], (x, y))]
            gmsh.model.addPhysicalGroup(2, s, tag)
        gmsh.option.setNumber("Mesh.MeshSizeMax", 0.01)
        gmsh.model.mesh.generate(2)
        gmsh.write(str(path))
        gmsh.finalize()
    comm.barrier()


def test_zones_from_the_cell_tags_of_a_gmsh_mesh(comm, tmp_path_factory):
    from h3d_fenicsx.fem.biaxial import read_rectangle
    from h3d_fenicsx.fem.initial_state import zone_field

    folder = comm.bcast(str(tmp_path_factory.mktemp("zones")) if comm.rank == 0 else None)
    path = f"{folder}/zones.msh"
    _two_zone_rectangle(path, comm)
    msh, width, height, tags = read_rectangle(path, comm, with_cell_tags=True)
    assert (width, height) == pytest.approx((0.05, 0.1))
    spec = BiaxialSpecimen(comm, BiaxialSettings(width=width, height=height), _material(),
                           mesh=msh)
    op = spec.operator
    e0 = field_values(op, zone_field(op, tags, {2: 0.7}, Uniform(0.53)))
    y = op.point_coordinates()[:, 1]
    # every point (owned and ghost) carries the e0 of its cell's zone
    np.testing.assert_array_equal(e0, np.where(y > 0.05, 0.7, 0.53))
    with pytest.raises(ValueError, match=r"zone tag\(s\) \[5\] are not allowed: no cell "
                                         r"carries them; the mesh's cell tags are \[1, 2\]"):
        zone_field(op, tags, {5: 0.7}, Uniform(0.53))
