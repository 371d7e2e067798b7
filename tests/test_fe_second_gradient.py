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
from h3d_fenicsx.point import laboratory  # noqa: E402

P0 = 200e3
ORIENTATIONS = "turned:8x8x8+sym"


@pytest.fixture(scope="module")
def preloaded():
    """A 3D-H material and its state after isotropic compression to p0."""
    m = H3DMaterial(default_parameters().with_overrides(orientations=ORIENTATIONS, substeps=1))
    return m, laboratory.isotropic_compression(m, P0, 20).state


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


@pytest.mark.slow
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
    # On tetrahedra DG0 multipliers outnumber the u and v unknowns together
    # (cylinder_n3: 3564 against 3216): counted from the topology, then refused.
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


def _shear_layer(comm, n, D, D_in_load):
    """Elastic second-gradient layer ``u = (sin(k y), 0)`` on the unit square, loaded by
    the body force of that exact solution (``u`` held on the boundary; the natural
    condition D dv/dn = 0 holds for it: g'' = 0 at y = 0, 1); returns (max nodal error of
    u_x, its exact maximum 1, L2 error of lambda_xy, L2 norm of lambda_xy)."""
    from h3d_fenicsx.law.elastic import LinearElastic

    E, nu = 1e6, 0.25
    G = E / (2 * (1 + nu))
    k = np.pi
    msh = dmesh.create_unit_square(comm, n, n, dmesh.CellType.triangle)
    W = sg.mixed_space(msh)
    w, dw = fem.Function(W), fem.Function(W)
    op = MaterialOperator(msh, LinearElastic(E, nu), ufl.split(dw)[0], quadrature_degree=2)
    law = sg.SecondGradientLaw(D)
    x = ufl.SpatialCoordinate(msh)
    # Strong form (Chambon et al. 2001): -div(sigma + lambda) = f with lambda = -D lap(v),
    # v = grad u; here sigma_xy = G g', lambda_xy = -D g''', so f_x = (G k^2 + D k^4) g.
    D_load = D if D_in_load else 0.0
    f = ufl.as_vector([(G * k**2 + D_load * k**4) * ufl.sin(k * x[1]), 0.0])

    def external(test):
        return ufl.inner(f, ufl.split(test)[0]) * ufl.dx(domain=msh, degree=6)

    Vu, _ = W.sub(0).collapse()
    g = fem.Function(Vu)
    g.interpolate(lambda p: np.vstack([np.sin(k * p[1]), 0 * p[0]]))
    msh.topology.create_connectivity(1, 2)
    dofs = fem.locate_dofs_topological((W.sub(0), Vu), 1,
                                       dmesh.exterior_facet_indices(msh.topology))
    bc = fem.dirichletbc(g, dofs, W.sub(0))
    solver = StepSolver(op, dw, external, [bc], force_scale=G, rtol=1e-12, atol=1e-14,
                        internal=sg.internal_work(law, op, w, dw), prefix="sg_layer_",
                        options_extra=sg.SOLVER_OPTIONS)
    assert solver.solve().converged
    ux = dw.sub(0).collapse().x.array.reshape(-1, 2)[:, 0]
    exact = g.x.array.reshape(-1, 2)[:, 0]
    err = comm.allreduce(np.abs(ux - exact).max(initial=0.0), op=MPI.MAX)
    lam = ufl.split(dw)[2][0, 1]
    lam_exact = D * k**3 * ufl.cos(k * x[1])
    dx = ufl.dx(domain=msh, degree=4)
    l2 = [np.sqrt(comm.allreduce(fem.assemble_scalar(fem.form(e * dx)), op=MPI.SUM))
          for e in ((lam - lam_exact) ** 2, lam_exact**2)]
    return err, 1.0, l2[0], l2[1]


def test_second_gradient_term_on_a_shear_layer(comm):
    # The D block and the multiplier, not just the homogeneous case: with D = G / k^2
    # the double stress carries half of the load. The FE solution converges to the
    # exact one (u and lambda = -D lap(grad u)), while leaving D out of the load gives
    # an error of the order of the solution itself.
    G = 1e6 / 2.5
    D = G / np.pi**2
    coarse = _shear_layer(comm, 4, D, True)
    fine = _shear_layer(comm, 8, D, True)
    # Measured: u 0.026, 0.0065, 0.0016 at n = 4, 8, 16 (order 2); lambda 33 %, 18 %,
    # 9.6 % in L2 (order 1, as DG0).
    assert fine[0] <= 1e-2 and fine[0] < coarse[0] / 3
    assert fine[2] <= 0.25 * fine[3] and fine[2] < 0.7 * coarse[2]
    wrong = _shear_layer(comm, 8, D, False)
    # Without D in the load the interior amplitude halves (u = sin k y is held on the
    # sides): an error 15 times that of the consistent load.
    assert wrong[0] > 10 * fine[0]
