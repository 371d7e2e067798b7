"""The lighter FE step: the committed state protected without copies, the last Newton
iterate evaluated without its tangent, the re-equilibration by fractions of the
out-of-balance and its start from the last factorisation."""

import numpy as np
import pytest
from conftest import require

dolfinx = require("dolfinx")

import ufl  # noqa: E402
from dolfinx import fem, mesh  # noqa: E402
from mpi4py import MPI  # noqa: E402

from h3d_fenicsx.fem import solver as fem_solver  # noqa: E402
from h3d_fenicsx.fem.operator import MaterialOperator, mandel_strain  # noqa: E402
from h3d_fenicsx.fem.solver import LoadStepper  # noqa: E402
from h3d_fenicsx.fem.triaxial import TriaxialSettings, TriaxialSpecimen, run_triaxial  # noqa: E402
from h3d_fenicsx.law.elastic import LinearElastic  # noqa: E402
from h3d_fenicsx.law.h3d import H3DMaterial  # noqa: E402
from h3d_fenicsx.law.parameters import default_parameters  # noqa: E402
from h3d_fenicsx.point import laboratory  # noqa: E402

P0 = 200e3
#: History columns that count (iterations, events): equal under any rounding.
COUNT_COLUMNS = ("step", "newton_iterations", "d_eps_a", "attempts", "event_rounds", "events",
                 "reequilibration_cuts")


def _material():
    return H3DMaterial(default_parameters().with_overrides(orientations="turned:12x12x12+sym",
                                                           substeps=1))


def _settings(mesh_path, out, **kw):
    base = dict(mesh=mesh_path, confining_pressure=P0, final_axial_strain=0.005,
                axial_step=1e-3, step_growth=1.0, degree=1, quadrature_degree=1, output=out,
                write_every=0)
    base.update(kw)
    return TriaxialSettings(**base)


@pytest.fixture(scope="module")
def preload():
    return laboratory.isotropic_compression(_material(), P0, n_steps=20).state


def _elastic_operator():
    msh = mesh.create_box(MPI.COMM_WORLD, [[0, 0, 0], [1, 1, 1]], [2, 2, 2],
                          mesh.CellType.tetrahedron)
    V = fem.functionspace(msh, ("Lagrange", 1, (3,)))
    du = fem.Function(V)
    op = MaterialOperator(msh, LinearElastic(30e6, 0.3), du, quadrature_degree=1)
    v, w = ufl.TestFunction(V), ufl.TrialFunction(V)
    residual = ufl.inner(op.sigma, mandel_strain(v)) * op.dx
    _, _, handle = op.replace_in(residual, ufl.derivative(residual, du, w))

    def evaluate(scale):
        du.interpolate(lambda x: np.vstack([scale * x[0], -scale * x[1], 0.5 * scale * x[2]]))
        op.evaluate(handle)

    return op, evaluate


def test_committed_state_is_protected_and_restored_without_copies():
    op, evaluate = _elastic_operator()
    c = op.counters
    # A step that converges twice (increment, re-equilibration) and is then undone.
    op.protect_committed()
    start = op.state0.copy()
    evaluate(1e-4)
    op.advance()
    evaluate(2e-4)  # would overwrite the protected buffer: goes to a third one
    op.advance()
    assert c.get("state buffers allocated") == 1 and c.get("state bytes copied", 0) == 0
    assert not np.array_equal(op.state0, start)
    op.restore_committed()
    np.testing.assert_array_equal(op.state0, start)
    np.testing.assert_array_equal(op.state1, start)  # as after revert (the one copy)
    assert c["state bytes copied"] == start.nbytes
    n = op.n_owned_points * 6
    np.testing.assert_array_equal(op.stress_function.x.array[:n], start[:, :6].ravel()[:n])
    # Steps that succeed copy nothing and reuse the three buffers.
    for k in range(3):
        op.protect_committed()
        evaluate(1e-4 * (k + 1))
        op.advance()
        evaluate(1e-4 * (k + 2))
        op.advance()
        op.release_committed()
    assert c["state buffers allocated"] == 1 and c["state bytes copied"] == start.nbytes
    # Events committed into the protected state itself: copied first, then restorable.
    committed = op.state0.copy()
    op.protect_committed()
    op.commit_events()
    assert op.state0 is not op._protected
    op.restore_committed()
    np.testing.assert_array_equal(op.state0, committed)


@pytest.mark.parametrize("margin", [0.0, 1e300])
def test_stress_only_last_iterates_change_no_number(comm, small_mesh, shared_tmp, preload,
                                                    monkeypatch, margin):
    """Skipping the tangent of an iterate expected to converge is exact: never skipping
    (margin 0) and always skipping and updating again when Newton goes on (a huge
    margin) give the same history, bit for bit, with buckling events in it."""
    default, spec, _ = run_triaxial(comm, _settings(small_mesh, shared_tmp / "d"),
                                    _material(), initial_state=preload, write_fields=False)
    counts = dict(spec.counters)
    assert default["events"].sum() > 0 and counts.get("stress-only updates", 0) > 0
    assert counts.get("tangent re-evaluations", 0) == 0
    monkeypatch.setattr(fem_solver.StepSolver, "CONVERGENCE_MARGIN", margin)
    other, spec, _ = run_triaxial(comm, _settings(small_mesh, shared_tmp / "o"), _material(),
                                  initial_state=preload, write_fields=False)
    for key in default:
        if key == "wall_s":
            continue
        if comm.size == 1 or key in COUNT_COLUMNS:
            np.testing.assert_array_equal(other[key], default[key], err_msg=key)
        else:
            # Under MPI these two runs differed by 4e-15 (relative) in q once, inside the
            # test suite; the same two runs in a script of their own agree bit for bit.
            # A wrong tangent would change the Newton path, far above that.
            np.testing.assert_allclose(other[key], default[key], rtol=1e-13, atol=1e-13 * P0,
                                       err_msg=key)
    if margin == 0.0:
        assert spec.counters.get("stress-only updates", 0) == 0
        assert spec.counters["constitutive updates"] == counts["constitutive updates"]
    else:
        assert spec.counters["tangent re-evaluations"] > 0


def test_partial_reequilibration_removes_its_fraction(comm, small_mesh, shared_tmp, preload):
    """solve_rest(f) leaves (1 - f) of the out-of-balance of the committed state."""
    spec = TriaxialSpecimen(comm, _settings(small_mesh, shared_tmp), _material())
    spec.operator.set_state(np.broadcast_to(preload, spec.operator.state0.shape))
    spec.pressure.value = P0

    def set_axial(t_a, t_b):
        spec.top_increment.value = -(t_b - t_a) * spec.height

    stepper = LoadStepper(spec.axial_solver, spec.u, set_axial, dt=1e-3, dt_min=1e-5)
    problem = stepper.problem
    assert problem.solve_increment(0.0, 1e-3).converged
    assert problem.commit_events() > 0
    problem.set_load(1e-3, 1e-3)  # the loads of the re-equilibration: no top increment
    before = spec.axial_solver.committed_residual().copy()
    assert problem.solve_rest(0.5).converged
    after = spec.axial_solver.committed_residual().copy()
    expected = before.copy()
    expected.scale(0.5)
    expected.axpy(-1.0, after)
    # The Newton tolerance is 1e-9 of the initial residual (plus an absolute floor).
    assert expected.norm() <= 1e-7 * before.norm(), (expected.norm(), before.norm())
    for vec in (before, after, expected):
        vec.destroy()


def test_reequilibration_predictor_keeps_the_answer(comm, small_mesh, shared_tmp, preload,
                                                    monkeypatch):
    """Starting the re-equilibrations from the last factorisation of the step changes
    the Newton path only: the same events, the same response to the tolerance."""
    predicted, spec, _ = run_triaxial(comm, _settings(small_mesh, shared_tmp / "p"),
                                      _material(), initial_state=preload, write_fields=False)
    assert spec.counters["predictor solves"] > 0
    init = fem_solver.SpecimenStep.__init__

    def without_predictor(self, *args, **kwargs):
        init(self, *args, **kwargs)
        self.rest_predictor = False

    monkeypatch.setattr(fem_solver.SpecimenStep, "__init__", without_predictor)
    plain, spec, _ = run_triaxial(comm, _settings(small_mesh, shared_tmp / "z"), _material(),
                                  initial_state=preload, write_fields=False)
    assert spec.counters.get("predictor solves", 0) == 0
    for key in ("events", "event_rounds", "attempts", "d_eps_a"):
        np.testing.assert_array_equal(predicted[key], plain[key], err_msg=key)
    for key, floor in (("q", P0), ("p", P0), ("eps_v", 1e-4), ("avg_void_ratio", 1.0)):
        np.testing.assert_allclose(predicted[key], plain[key], rtol=1e-8, atol=1e-8 * floor,
                                   err_msg=key)
