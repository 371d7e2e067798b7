"""The second-gradient mixed formulation: exact discrete solutions, unknown counts, inputs.

A homogeneous deformation ``u = G x`` (G any constant, non-symmetric gradient) is an
exact discrete solution of the mixed problem (Chambon et al. 2001): ``v = G`` is in
the P1 (Q1) space, ``grad v = 0`` so there is no double stress, ``grad u - v = 0`` so
the constraint and the penalty vanish, and ``lambda = 0``; the stress is uniform, so
with ``u = G x`` prescribed on the whole boundary the classical part is in equilibrium
too. Checked: the Newton residual at that solution is round-off, and Newton from zero
finds it, in 2D (triangles, P2/P1/DG0) and 3D (hexahedra, Q2/Q1/DG0), with the 3D-H law.
"""

import numpy as np
import pytest
from conftest import MESHES, require

dolfinx = require("dolfinx")

import ufl  # noqa: E402
from dolfinx import fem  # noqa: E402
from dolfinx import mesh as dmesh  # noqa: E402
from mpi4py import MPI  # noqa: E402

from h3d_fenicsx.fem import second_gradient as sg  # noqa: E402
from h3d_fenicsx.fem.operator import MaterialOperator  # noqa: E402
from h3d_fenicsx.fem.solver import StepSolver  # noqa: E402
from h3d_fenicsx.law.h3d import H3DMaterial  # noqa: E402
from h3d_fenicsx.law.parameters import default_parameters  # noqa: E402
from h3d_fenicsx.point import drivers  # noqa: E402

P0 = 200e3
ORIENTATIONS = "turned:8x8x8+sym"


@pytest.fixture(scope="module")
def preloaded():
    """A 3D-H material and its state after isotropic compression to p0."""
    m = H3DMaterial(default_parameters().with_overrides(orientations=ORIENTATIONS, substeps=1))
    return m, drivers.isotropic_compression(m, P0, 20).state


def _affine_problem(mesh, material, state, G, law):
    """The mixed step problem with ``du = G x`` on the whole boundary; returns
    ``(solver, dw, exact)`` with ``exact`` the array of ``(G x, G, 0)``."""
    d = mesh.geometry.dim
    W = sg.mixed_space(mesh)
    w, dw = fem.Function(W), fem.Function(W)
    op = MaterialOperator(mesh, material, ufl.split(dw)[0], quadrature_degree=2)
    op.set_state(np.broadcast_to(state, op.state0.shape))
    Vu, _ = W.sub(0).collapse()
    g = fem.Function(Vu)
    g.interpolate(lambda x: G @ x[:d])
    fdim = mesh.topology.dim - 1
    mesh.topology.create_connectivity(fdim, mesh.topology.dim)
    facets = dmesh.exterior_facet_indices(mesh.topology)
    dofs = fem.locate_dofs_topological((W.sub(0), Vu), fdim, facets)
    bc = fem.dirichletbc(g, dofs, W.sub(0))
    zero = fem.Constant(mesh, np.zeros(d))

    def external(test):
        return ufl.inner(zero, ufl.split(test)[0]) * ufl.ds(domain=mesh)

    solver = StepSolver(op, dw, external, [bc], force_scale=P0, rtol=1e-12, atol=1e-13,
                        internal=sg.internal_work(law, op, w, dw), prefix=f"sg{d}_",
                        options_extra=sg.SOLVER_OPTIONS)
    exact = fem.Function(W)
    exact.sub(0).interpolate(lambda x: G @ x[:d])
    exact.sub(1).interpolate(lambda x: np.tile(G.reshape(-1, 1), (1, x.shape[1])))
    exact.x.scatter_forward()
    return solver, dw, exact


def _check_exact(solver, dw, exact, G, size):
    # The residual at the exact solution: round-off of nodal forces ~ p0 * size^(d-1).
    snes = solver.problem.solver
    x = exact.x.petsc_vec.copy()
    b = solver.problem.b.duplicate()
    snes.computeFunction(x, b)
    force = P0 * size ** (dw.function_space.mesh.geometry.dim - 1)
    assert b.norm() <= 1e-11 * force, b.norm() / force
    # Newton from zero finds it (unique), to round-off.
    dw.x.array[:] = 0.0
    result = solver.solve()
    assert result.converged, result.describe()
    W = dw.function_space
    for i, scale in ((0, np.abs(G).max() * size), (1, np.abs(G).max()), (2, P0)):
        _, dofs = W.sub(i).collapse()
        err = np.abs(dw.x.array[dofs] - exact.x.array[dofs]).max(initial=0.0)
        err = dw.function_space.mesh.comm.allreduce(err, op=MPI.MAX)
        assert err <= 1e-10 * scale, (sg.FIELDS[i], err / scale)
    x.destroy()
    b.destroy()


@pytest.mark.parametrize("law", [sg.SecondGradientLaw(500.0), sg.SecondGradientLaw(500.0, 1e7),
                                 sg.SecondGradientLaw(0.0, 1e7)],
                         ids=["D", "D_and_penalty", "penalty_only"])
def test_homogeneous_strain_is_exact_on_triangles(comm, preloaded, law):
    material, state = preloaded
    msh = dmesh.create_rectangle(comm, [[0.0, 0.0], [0.05, 0.1]], [2, 3],
                                 dmesh.CellType.triangle)
    # Compression with shear and rotation: a non-symmetric gradient.
    G = np.array([[4e-4, 3e-4], [-1e-4, -1.2e-3]])
    solver, dw, exact = _affine_problem(msh, material, state, G, law)
    _check_exact(solver, dw, exact, G, 0.1)


def test_homogeneous_strain_is_exact_on_hexahedra(comm, preloaded):
    material, state = preloaded
    msh = dmesh.create_box(comm, [[0.0, 0.0, 0.0], [0.05, 0.05, 0.1]], [1, 1, 2],
                           dmesh.CellType.hexahedron)
    G = np.array([[4e-4, 3e-4, 0.0], [-1e-4, 4e-4, 2e-4], [1e-4, 0.0, -1.2e-3]])
    solver, dw, exact = _affine_problem(msh, material, state, G, sg.SecondGradientLaw(500.0))
    counts = sg.unknown_counts(dw.function_space)
    # Q2: 3 x 3 x 5 nodes, 3 each; Q1: 2 x 2 x 3 vertices, 9 each; DG0: 2 cells, 9 each.
    assert counts == {"u": 135, "v": 108, "lambda": 18, "total": 261}
    _check_exact(solver, dw, exact, G, 0.1)


def test_unknown_counts_on_triangles(comm):
    nx, ny = 3, 5
    msh = dmesh.create_rectangle(comm, [[0.0, 0.0], [1.0, 1.0]], [nx, ny],
                                 dmesh.CellType.triangle)
    counts = sg.unknown_counts(sg.mixed_space(msh))
    u = 2 * (2 * nx + 1) * (2 * ny + 1)  # P2 nodes = vertices + edges of the grid
    v = 4 * (nx + 1) * (ny + 1)
    lam = 4 * 2 * nx * ny
    assert counts == {"u": u, "v": v, "lambda": lam, "total": u + v + lam}
    assert lam < u + v


def test_tetrahedra_are_refused_and_why(comm):
    # On tetrahedra DG0 multipliers outnumber the u and v unknowns together (issue 13:
    # cylinder_n3, 3564 against 3216): counted from the topology, then refused.
    from h3d_fenicsx.fem.mesh import read_specimen

    msh = read_specimen(MESHES / "cylinder_n3.msh", comm)[0]
    msh.topology.create_entities(1)
    n = {dim: msh.topology.index_map(dim).size_global for dim in (0, 1, 3)}
    lam, u, v = 9 * n[3], 3 * (n[0] + n[1]), 9 * n[0]
    assert (lam, u + v) == (3564, 3216)
    with pytest.raises(ValueError, match="tetrahedra"):
        sg.mixed_space(msh)


def test_bad_laws_are_refused():
    with pytest.raises(ValueError, match="D = -1.0"):
        sg.SecondGradientLaw(-1.0)
    with pytest.raises(ValueError, match="r = -2.0"):
        sg.SecondGradientLaw(1.0, -2.0)
    with pytest.raises(ValueError, match="penalty r > 0"):
        sg.SecondGradientLaw(0.0)
