"""The external operator reproduces the pure-UFL elastic residual and Jacobian."""

import numpy as np
import pytest
from conftest import require

dolfinx = require("dolfinx")

import ufl  # noqa: E402
from dolfinx import fem, mesh  # noqa: E402
from dolfinx.fem.petsc import assemble_matrix, assemble_vector  # noqa: E402
from mpi4py import MPI  # noqa: E402
from petsc4py import PETSc  # noqa: E402

from h3d_fenicsx.fem.operator import MaterialOperator, mandel_strain  # noqa: E402
from h3d_fenicsx.law.elastic import LinearElastic  # noqa: E402
from h3d_fenicsx.law.material import mandel_from_tensor  # noqa: E402

E, NU = 30e6, 0.27


def _setup(degree):
    comm = MPI.COMM_WORLD
    msh = mesh.create_box(comm, [[0, 0, 0], [1, 0.7, 0.5]], [3, 2, 2], mesh.CellType.tetrahedron)
    V = fem.functionspace(msh, ("Lagrange", degree, (3,)))
    du = fem.Function(V)
    # A smooth, non-homogeneous increment: quadratic in space.
    du.interpolate(lambda x: np.vstack([1e-3 * x[0] * x[1], -2e-3 * x[2] ** 2, 5e-4 * x[0] * x[2]]))
    material = LinearElastic(E, NU)
    op = MaterialOperator(msh, material, du, quadrature_degree=2 * (degree - 1) or 1)
    return msh, V, du, material, op


@pytest.mark.parametrize("degree", [1, 2])
def test_residual_and_jacobian_equal_pure_ufl(degree):
    msh, V, du, material, op = _setup(degree)
    # A committed state with a non-zero initial stress sigma0 (same at every point).
    sigma0 = np.array([[-1e5, 2e4, 0.0], [2e4, -2e5, 5e3], [0.0, 5e3, -1.5e5]])
    state = material.initial_state(1)
    state[0, :6] = mandel_from_tensor(sigma0)
    op.set_state(state)

    v, w = ufl.TestFunction(V), ufl.TrialFunction(V)
    residual = ufl.inner(op.sigma, mandel_strain(v)) * op.dx
    jacobian = ufl.derivative(residual, du, w)
    f_form, j_form, handle = op.replace_in(residual, jacobian)
    op.evaluate(handle)
    b_ext = assemble_vector(fem.form(f_form))
    a_ext = assemble_matrix(fem.form(j_form))
    a_ext.assemble()

    lam = E * NU / ((1 + NU) * (1 - 2 * NU))
    mu = E / (2 * (1 + NU))

    def sigma(u):
        eps = ufl.sym(ufl.grad(u))
        return fem.Constant(msh, sigma0) + lam * ufl.tr(eps) * ufl.Identity(3) + 2 * mu * eps

    ufl_res = ufl.inner(sigma(du), ufl.sym(ufl.grad(v))) * op.dx
    ufl_jac = ufl.derivative(ufl_res, du, w)
    b_ufl = assemble_vector(fem.form(ufl_res))
    a_ufl = assemble_matrix(fem.form(ufl_jac))
    a_ufl.assemble()
    for b in (b_ext, b_ufl):
        b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)

    diff_b = b_ext.copy()
    diff_b.axpy(-1.0, b_ufl)
    assert diff_b.norm() <= 1e-12 * b_ufl.norm()
    assert b_ufl.norm() > 0
    a_ext.axpy(-1.0, a_ufl)
    assert a_ext.norm() <= 1e-12 * a_ufl.norm()


def test_advance_and_revert_manage_the_state():
    msh, V, du, material, op = _setup(1)
    v, w = ufl.TestFunction(V), ufl.TrialFunction(V)
    residual = ufl.inner(op.sigma, mandel_strain(v)) * op.dx
    _, _, handle = op.replace_in(residual, ufl.derivative(residual, du, w))
    op.evaluate(handle)
    trial = op.state1.copy()
    assert np.abs(trial).max() > 0 and np.abs(op.state0).max() == 0
    op.revert()
    assert np.abs(op.state1).max() == 0
    assert np.abs(op.stress_function.x.array).max() == 0
    op.evaluate(handle)
    op.advance()
    np.testing.assert_array_equal(op.state0, trial)
    # Owned points carry exactly the committed stress (ghost cells get their
    # owner's values, equal to round-off).
    n = op.n_owned_points * 6
    np.testing.assert_array_equal(
        op.stress_function.x.array[:n], material.stress_of(trial).ravel()[:n]
    )
