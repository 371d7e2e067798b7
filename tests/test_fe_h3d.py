"""The 3D-H law in the FE solve: against the material point, across ranks, Newton, failures."""


import numpy as np
import pytest
from conftest import (
    assert_specimen_is_material_point,
    assert_triaxial_histories_agree,
    require,
    run_demo,
)

dolfinx = require("dolfinx")

from mpi4py import MPI  # noqa: E402

from h3d_fenicsx.fem.solver import LoadStepper  # noqa: E402
from h3d_fenicsx.fem.triaxial import TriaxialSettings, TriaxialSpecimen, run_triaxial  # noqa: E402
from h3d_fenicsx.law.h3d import H3DMaterial  # noqa: E402
from h3d_fenicsx.law.parameters import default_parameters  # noqa: E402
from h3d_fenicsx.point import laboratory  # noqa: E402

P0 = 200e3
#: A set fine enough to keep a load-carrying core to 10 % and cheap enough for tests.
ORIENTATIONS = "turned:12x12x12+sym"


def _params():
    return default_parameters().with_overrides(orientations=ORIENTATIONS, substeps=1)


def _material():
    return H3DMaterial(_params())


def _settings(mesh, out, **kw):
    base = dict(mesh=mesh, confining_pressure=P0, final_axial_strain=0.10, axial_step=1e-3,
                step_growth=1.0, degree=1, quadrature_degree=1, output=out, write_every=0)
    base.update(kw)
    return TriaxialSettings(**base)


@pytest.fixture(scope="module")
def material_point():
    """Isotropic compression, then drained triaxial along x3, at one point."""
    return laboratory.isotropic_then_drained(_material(), P0, 0.10, 1e-3, axis="x3", n_iso=20)


def test_homogeneous_specimen_equals_material_point(comm, small_mesh, shared_tmp, material_point):
    mp = material_point
    fe, spec, stepper = run_triaxial(comm, _settings(small_mesh, shared_tmp), _material(),
                                     initial_state=mp.initial_state, write_fields=False)
    n_points = comm.allreduce(spec.operator.n_owned_points)
    # Same increments on both sides (no cut-back anywhere), so row i = row i.
    assert_specimen_is_material_point(fe, mp, n_points, stepper)
    assert fe["eps_a"][-1] >= 0.10 - 1e-12
    q_scale = np.abs(mp.q).max()
    # The FE response is the homogeneous one: the reaction agrees with the average.
    np.testing.assert_allclose(fe["q_avg"], fe["q"], atol=1e-6 * q_scale)


@pytest.mark.skipif(MPI.COMM_WORLD.size == 1, reason="mpi: compares 1 rank with the MPI run")
def test_one_rank_and_two_ranks_agree_with_events(comm, small_mesh, shared_tmp, material_point):
    mp = material_point
    kw = dict(final_axial_strain=0.04)
    par, _, _ = run_triaxial(comm, _settings(small_mesh, shared_tmp / "par", **kw), _material(),
                             initial_state=mp.initial_state, write_fields=False)
    ser, _, _ = run_triaxial(MPI.COMM_SELF, _settings(small_mesh, shared_tmp / f"s{comm.rank}",
                                                      **kw),
                             _material(), initial_state=mp.initial_state, write_fields=False)
    assert_triaxial_histories_agree(par, ser, P0)


def _terminal_order(norms, floor):
    """Observed order of the last three residual norms above the round-off floor.

    ``log(r2 / r1) / log(r1 / r0)``; None when fewer than three norms lie above
    the floor or they do not decrease (the sliding set still changing).
    """
    r = [x for x in norms if x > floor][-3:]
    if len(r) < 3 or not (r[0] > r[1] > r[2]):
        return None
    return np.log(r[2] / r[1]) / np.log(r[1] / r[0])


def test_newton_iterations_before_the_peak(comm, small_mesh, shared_tmp, material_point):
    # The increment of the default demo, 2e-4, and a little more.
    fe, _, _ = run_triaxial(comm, _settings(small_mesh, shared_tmp, axial_step=2.5e-4,
                                            final_axial_strain=0.03),
                            _material(), initial_state=material_point.initial_state,
                            write_fields=False)
    peak = material_point.eps_a[int(np.argmax(material_point.q))]
    assert peak > 0.03  # the whole run is before the peak
    its = fe["newton_iterations"][1:]
    assert its.max() <= 6, its


def test_newton_converges_quadratically(comm, small_mesh, shared_tmp, material_point):
    # Larger increments, so that each solve has iterations to measure.
    _, spec, stepper = run_triaxial(comm, _settings(small_mesh, shared_tmp,
                                                    final_axial_strain=0.006),
                                    _material(), initial_state=material_point.initial_state,
                                    write_fields=False)
    # Quadratic convergence once the set of sliding contacts has settled: the
    # tangent is the derivative of the stress. Floor: round-off of the nodal forces
    # (measured: converged steps end at 2e-14 to 5e-14 of P0 times the area, serial and
    # on 2 ranks; the floor is 1e-13 of it, so a last quadratic iterate at 6e-13 counts).
    floor = 1e-13 * P0 * spec.area
    orders = [_terminal_order(s.residual_norms, floor) for s in stepper.history]
    measured = [o for o in orders if o is not None]
    assert orders[0] is not None and len(measured) >= 3, orders
    assert min(measured) >= 1.8, (orders, [s.residual_norms for s in stepper.history])


class FailsAboveStrain(H3DMaterial):
    """3D-H, but the stress is NaN when a strain increment exceeds a threshold."""

    threshold = 1.5e-3

    def update(self, deps, state0, stress, tangent, state1):
        super().update(deps, state0, stress, tangent, state1)
        if np.abs(deps).max() > self.threshold:
            stress[:] = np.nan


def test_failed_step_restores_the_committed_state(comm, small_mesh, shared_tmp, material_point):
    material = FailsAboveStrain(_params())
    spec = TriaxialSpecimen(comm, _settings(small_mesh, shared_tmp), material)
    op = spec.operator
    spec.pressure.value = P0
    op.set_state(np.broadcast_to(material_point.initial_state, op.state0.shape))

    def set_axial(t_a, t_b):
        spec.top_increment.value = -(t_b - t_a) * spec.height

    stepper = LoadStepper(spec.axial_solver, spec.u, set_axial, dt=1e-3, dt_min=1e-5, grow=1.0)
    steps = stepper.run(0.0, 0.004)  # some sliding and buckling first
    assert sum(s.events for s in steps) > 0
    state, u = op.state0.copy(), spec.u.x.array.copy()
    ok, info = stepper.try_step(0.004, 4e-3)  # the material refuses this increment
    assert not ok
    np.testing.assert_array_equal(op.state0, state)
    np.testing.assert_array_equal(op.state1, state)
    np.testing.assert_array_equal(spec.u.x.array, u)
    n = op.n_owned_points * 6
    np.testing.assert_array_equal(op.stress_function.x.array[:n],
                                  material.stress_of(state).ravel()[:n])
    # Cut back and retried: the run goes on with accepted increments only.
    stepper.dt = stepper.dt_max = 4e-3
    more = stepper.run(0.004, 0.008)
    assert stepper.n_failures >= 1 and max(s.dt for s in more) <= material.threshold


@pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="mpi: runs the demo in a subprocess")
@pytest.mark.parametrize(
    "args, message",
    [
        (["--phi-g", "70"], "phi_g"),
        (["--orientations", "no-such-set"], "no-such-set"),
        (["--p0", "0"], "p0 = 0.0"),
        (["--params", "PARAMS"], "e0"),
    ],
)
def test_demo_rejects_bad_input_before_the_mesh(args, message, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("kn = 1.5e5\nkt_over_kn = 0.5\nphi_g = 27.0\ne0 = 1.5\nr_g = 3.0e-4\n")
    args = [str(bad) if a == "PARAMS" else a for a in args]
    result = run_demo(tmp_path, *args)
    assert result.returncode == 2, result.stdout + result.stderr
    assert message in result.stdout
    assert "cells" not in result.stdout  # failed before the mesh was read


@pytest.mark.slow
@pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="mpi: runs mpirun itself")
def test_quick_demo_under_mpirun(tmp_path):
    result = run_demo(tmp_path, "--quick", "--final-strain", "3", ranks=2, timeout=600)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    history = np.genfromtxt(tmp_path / "history.csv", delimiter=",", names=True)
    assert np.isclose(history["eps_a"][-1], 0.03)
    assert history["q"].max() > 100e3 and history["avg_buckled_fraction"][-1] > 0
    for name in ("history.png", "fields.xdmf", "fields.h5", "run.json"):
        assert (tmp_path / name).is_file()
    # The fields, read back from the file: smooth platens give a homogeneous
    # specimen, so every cell average equals the specimen average of the CSV.
    h5py = require("h5py")
    with h5py.File(tmp_path / "fields.h5", "r") as f:
        last = max(f["Function/void_ratio"].keys(), key=lambda k: float(k.replace("_", ".")))
        assert np.isclose(float(last.replace("_", ".")), 0.03)
        for name in ("void_ratio", "buckled_fraction", "sliding_fraction", "mean_alpha_a",
                     "mean_alpha_b"):
            cells = f[f"Function/{name}/{last}"][:].ravel()
            np.testing.assert_allclose(cells, history[f"avg_{name}"][-1], rtol=1e-6, atol=1e-9)
        stress = f[f"Function/stress/{last}"][:].reshape(-1, 3, 3)
        u = f[f"Function/displacement/{last}"][:]
        x = f["Mesh/mesh/geometry"][:]
    sigma_r, sigma_a = -stress[:, 0, 0], -stress[:, 2, 2]
    np.testing.assert_allclose(sigma_r, 200e3, rtol=1e-6)
    np.testing.assert_allclose(sigma_a - sigma_r, history["q"][-1], rtol=1e-6)
    # The top moved down by eps_a H (from the start of axial loading).
    top = np.isclose(x[:, 2], x[:, 2].max())
    np.testing.assert_allclose(u[top, 2], -0.03 * x[:, 2].max(), rtol=1e-9)
