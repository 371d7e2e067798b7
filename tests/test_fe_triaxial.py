"""The FE triaxial test with the elastic reference law: exact answers, MPI, I/O, failures."""


import numpy as np
import pytest
from conftest import require, run_demo

dolfinx = require("dolfinx")

from mpi4py import MPI  # noqa: E402

from h3d_fenicsx.fem.output import read_history  # noqa: E402
from h3d_fenicsx.fem.solver import LoadStepper, StepFailure  # noqa: E402
from h3d_fenicsx.fem.triaxial import TriaxialSettings, TriaxialSpecimen, run_triaxial  # noqa: E402
from h3d_fenicsx.law.elastic import LinearElastic  # noqa: E402

E, NU, P0 = 40e6, 0.25, 150e3


def _settings(mesh, out, **kw):
    base = dict(mesh=mesh, confining_pressure=P0, final_axial_strain=0.02, axial_step=4e-3,
                isotropic_steps=2, output=out, write_every=2)
    base.update(kw)
    return TriaxialSettings(**base)


def test_elastic_triaxial_is_exact_at_every_step(comm, small_mesh, shared_tmp):
    history, spec, _ = run_triaxial(comm, _settings(small_mesh, shared_tmp), LinearElastic(E, NU))
    ea = history["eps_a"][1:]
    assert len(ea) == 5 and np.isclose(ea[-1], 0.02)
    np.testing.assert_allclose(history["q"][1:], E * ea, rtol=1e-8)
    np.testing.assert_allclose(history["eps_v"][1:], (1 - 2 * NU) * ea, rtol=1e-8)
    # The platen reaction agrees with the volume average of the stress.
    np.testing.assert_allclose(history["q_avg"][1:], history["q"][1:], rtol=1e-8)
    np.testing.assert_allclose(history["sigma_r_avg"], P0, rtol=1e-8)
    # A linear law: Newton converges in one iteration from zero (the first
    # step) and at most two in any step; with the predictor (the previous
    # increment) later steps may already be converged at iteration 0.
    its = history["newton_iterations"][1:]
    assert its[0] == 1 and its.max() <= 2
    reason = spec.axial_solver.problem.solver.getConvergedReason()
    assert reason in (2, 3)  # CONVERGED_FNORM_ABS / _RELATIVE


def test_fields_read_back_from_file(comm, small_mesh, shared_tmp):
    h5py = require("h5py")
    history, spec, _ = run_triaxial(comm, _settings(small_mesh, shared_tmp), LinearElastic(E, NU))
    comm.barrier()
    if comm.rank != 0:
        return
    ea = history["eps_a"][-1]
    # Homogeneous solution: isotropic part, then the axial increments.
    k = E / (3 * (1 - 2 * NU))
    e_iso = -P0 / (3 * k)
    strain = np.array([e_iso + NU * ea, e_iso + NU * ea, e_iso - ea])
    sigma = np.diag([-P0, -P0, -P0 - E * ea])
    with h5py.File(shared_tmp / "fields.h5", "r") as f:
        x = f["Mesh/mesh/geometry"][:]
        steps = sorted(f["Function/displacement"].keys(), key=lambda s: float(s.replace("_", ".")))
        assert len(steps) == 4  # t = 0, steps 2 and 4, and the last one (5)
        u = f[f"Function/displacement/{steps[-1]}"][:]
        s = f[f"Function/stress/{steps[-1]}"][:]
        vol = f[f"Function/volumetric_strain/{steps[-1]}"][:]
    np.testing.assert_allclose(u, x * strain, atol=1e-12 * np.abs(x * strain).max())
    np.testing.assert_allclose(s.reshape(-1, 3, 3), np.broadcast_to(sigma, (len(s), 3, 3)),
                               atol=1e-8 * np.abs(sigma).max())
    np.testing.assert_allclose(vol.ravel(), strain.sum(), rtol=1e-8)
    # The CSV holds the same history.
    csv = read_history(shared_tmp / "history.csv")
    np.testing.assert_array_equal(csv["q"], history["q"])
    assert (shared_tmp / "history.png").stat().st_size > 1000
    assert (shared_tmp / "run.json").is_file()


@pytest.mark.skipif(MPI.COMM_WORLD.size == 1, reason="mpi: compares 1 rank with the MPI run")
def test_one_rank_and_all_ranks_agree(comm, small_mesh, shared_tmp):
    kw = dict(final_axial_strain=0.012, axial_step=3e-3)
    par, _, _ = run_triaxial(comm, _settings(small_mesh, shared_tmp / "par", **kw),
                             LinearElastic(E, NU), write_fields=False)
    out = shared_tmp / f"ser{comm.rank}"
    ser, _, _ = run_triaxial(MPI.COMM_SELF, _settings(small_mesh, out, **kw),
                             LinearElastic(E, NU), write_fields=False)
    for key in ("d_eps_a", "newton_iterations", "events"):
        np.testing.assert_array_equal(par[key], ser[key])
    for key in ("eps_a", "q", "p", "eps_v", "q_avg"):
        np.testing.assert_allclose(par[key], ser[key], rtol=1e-10, atol=1e-10 * P0)


class FailsAboveStrain(LinearElastic):
    """Elastic, but returns NaN when a strain increment exceeds a threshold."""

    def __init__(self, threshold):
        super().__init__(E, NU)
        self.threshold = threshold

    def update(self, deps, state0, stress, tangent, state1):
        super().update(deps, state0, stress, tangent, state1)
        if np.abs(deps).max() > self.threshold:
            stress[:] = np.nan


def test_failed_step_is_cut_back_and_never_committed(comm, small_mesh, shared_tmp):
    material = FailsAboveStrain(threshold=2.5e-3)
    settings = _settings(small_mesh, shared_tmp, axial_step=4e-3, final_axial_strain=0.008)
    spec = TriaxialSpecimen(comm, settings, material)
    spec.pressure.value = P0

    def set_axial(t_a, t_b):
        spec.top_increment.value = -(t_b - t_a) * spec.height

    stepper = LoadStepper(spec.axial_solver, spec.u, set_axial, dt=4e-3, dt_min=1e-4)
    op = spec.operator
    state_before, u_before = op.state0.copy(), spec.u.x.array.copy()
    ok, info = stepper.try_step(0.0, 4e-3)
    assert not ok and "NAN" in info.why.upper()
    # The committed state is the one before the failed attempt, exactly.
    np.testing.assert_array_equal(op.state0, state_before)
    np.testing.assert_array_equal(op.state1, state_before)
    np.testing.assert_array_equal(spec.u.x.array, u_before)
    assert np.all(spec.du.x.array == 0)
    assert np.all(op.stress_function.x.array == op.material.stress_of(state_before).ravel())
    # The stepper cuts the increment and completes the load with smaller steps.
    steps = stepper.run(0.0, 0.008)
    assert stepper.n_failures >= 1 and steps[0].attempts == 2
    assert max(s.dt for s in steps) <= 2.5e-3  # only increments the law accepts
    assert np.isclose(sum(s.dt for s in steps), 0.008)
    # And the final state is the elastic answer (nothing of the failed trials kept):
    # eps_zz = -0.008 with sigma_rr = -p0 gives sigma_zz = E eps_zz + 2 nu sigma_rr.
    r = spec.response()
    sigma_zz = r["reaction_z"] / spec.area
    np.testing.assert_allclose(sigma_zz, -E * 0.008 - 2 * NU * P0, rtol=1e-8)


def test_minimum_step_reached_raises(comm, small_mesh, shared_tmp):
    material = FailsAboveStrain(threshold=1e-12)  # the axial stage can never converge
    settings = _settings(small_mesh, shared_tmp, axial_step=1e-3, min_axial_step=2e-4)
    preloaded = material.initial_state(1)
    preloaded[0, :3] = -P0  # in equilibrium with the confining pressure
    with pytest.raises(StepFailure, match="minimum increment"):
        run_triaxial(comm, settings, material, initial_state=preloaded)
    # The outputs written so far are kept.
    comm.barrier()
    assert (shared_tmp / "history.csv").is_file()


def test_bad_inputs_name_the_value(comm, small_mesh, shared_tmp):
    with pytest.raises(FileNotFoundError, match="no_such.msh"):
        _settings(shared_tmp / "no_such.msh", shared_tmp).validate()
    bad = shared_tmp / "bad.msh"
    if comm.rank == 0:
        bad.write_text("this is not a mesh\n")
    comm.barrier()
    with pytest.raises(ValueError, match="bad.msh"):
        TriaxialSpecimen(comm, _settings(bad, shared_tmp), LinearElastic(E, NU))
    with pytest.raises(ValueError, match=r"-5"):
        LinearElastic(-5.0, 0.3)
    with pytest.raises(ValueError, match=r"0\.5"):
        LinearElastic(1e6, 0.5)
    for p0 in (0.0, -100.0):
        with pytest.raises(ValueError, match=f"p0 = {p0!r}"):
            _settings(small_mesh, shared_tmp, confining_pressure=p0).validate()


@pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="mpi: runs the demo in a subprocess")
@pytest.mark.parametrize(
    "args, message",
    [
        (["--mesh", "missing.msh"], "missing.msh"),
        (["--p0", "-20"], "p0 = -20.0 kPa"),
        (["--young", "-3"], "young = -3.0 MPa"),
    ],
)
def test_demo_rejects_bad_input(args, message, tmp_path):
    result = run_demo(tmp_path, "--material", "elastic", *args)
    assert result.returncode == 2, result.stdout + result.stderr
    assert message in result.stdout
