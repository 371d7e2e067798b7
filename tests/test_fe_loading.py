"""The one FE run loop (h3d_fenicsx.fem.loading): its settings, and the checkpoints and
continuation it gives every specimen, here the footing (the triaxial and the biaxial
runs: tests/test_fe_checkpoint.py, tests/test_fe_biaxial_restart.py). Runs serially and
under ``mpirun -n 2``.

A continued run equals the uninterrupted one bit for bit on one rank. On two ranks the
footing does not repeat itself bit for bit even without a restart: two fresh runs of the
plain formulation differed by 4e-15 relative in the footing pressure from the first
step on (measured; the mixed one likewise, see tests/test_fe_biaxial_restart.py), so
there the comparison allows 1e-10.
"""

import csv
import math
import os
import shlex
import subprocess
import sys

import numpy as np
import pytest
from conftest import REPO, edit_checkpoint_meta, require

dolfinx = require("dolfinx")
require("adios4dolfinx")

from mpi4py import MPI  # noqa: E402

from h3d_fenicsx.fem import checkpoint as ckpt  # noqa: E402
from h3d_fenicsx.fem.footing import FootingSettings, run_footing  # noqa: E402
from h3d_fenicsx.fem.loading import HistoryCSV, LoadSteps  # noqa: E402
from h3d_fenicsx.fem.run_control import RunInterrupted  # noqa: E402
from h3d_fenicsx.fem.triaxial import TriaxialSettings  # noqa: E402
from h3d_fenicsx.law.h3d import H3DMaterial  # noqa: E402
from h3d_fenicsx.law.parameters import default_parameters  # noqa: E402
from h3d_fenicsx.point.laboratory import isotropic_compression  # noqa: E402

Q0 = 100e3


# -- the stepping settings ---------------------------------------------------------------
GOOD = dict(final=0.1, first=0.01, minimum=1e-4, maximum=0.02, growth=1.5)


@pytest.mark.parametrize("change, message", [
    (dict(final=0.6), "final axial strain = 0.6 must be in (0, 0.5]"),
    (dict(final=math.nan), "final axial strain = nan must be in (0, 0.5]"),
    (dict(first=0.0), "axial strain step = 0.0 must be in (0, final axial strain = 0.1]"),
    (dict(first=0.2), "axial strain step = 0.2 must be in (0, final axial strain = 0.1]"),
    (dict(minimum=0.02),
     "minimum axial strain step = 0.02 must be in (0, axial strain step = 0.01]"),
    (dict(maximum=0.005), "maximum axial strain step = 0.005 must be >= axial strain step = 0.01"),
    (dict(growth=0.9), "step growth = 0.9 must be >= 1"),
    (dict(growth=math.inf), "step growth = inf must be >= 1"),
])
def test_load_steps_name_the_bad_value(change, message):
    with pytest.raises(ValueError) as err:
        LoadSteps(**(GOOD | change))
    assert str(err.value) == message


def test_load_steps_of_the_specimens():
    # the largest increment defaults to the first; the limits are those of the bounds
    assert LoadSteps(final=0.5, first=0.5, minimum=0.5).largest == 0.5
    assert LoadSteps(**GOOD).largest == 0.02
    # every specimen's settings are checked by the one class, in its own words
    with pytest.raises(ValueError, match=r"^minimum axial strain step = 0.01 must be"):
        TriaxialSettings(mesh=REPO / "meshes" / "cylinder_n2.msh", axial_step=1e-3,
                         min_axial_step=1e-2).validate()
    with pytest.raises(ValueError, match=r"^final settlement s/B = 0.7 must be in \(0, 0.5\]"):
        FootingSettings(final_settlement=0.7).validate()
    steps = FootingSettings(settlement_step=0.01, max_settlement_step=0.02,
                            step_growth=1.25).load_steps()
    assert (steps.first, steps.largest, steps.growth, steps.parameter) == (0.01, 0.02, 1.25,
                                                                          "s_over_B")


# -- the footing's checkpoints and continuation -------------------------------------------
def _material():
    return H3DMaterial(default_parameters().with_overrides(orientations="turned:8x8x8+sym",
                                                           substeps=1))


@pytest.fixture(scope="module")
def iso_state():
    return isotropic_compression(_material(), Q0, 20, axis="x2").state


def _settings(D, **kw):
    # Growing increments and buckling events from the first step: the controller's state
    # and the predictor matter for the continuation.
    base = dict(cells_under=1, D=D, final_settlement=0.03, settlement_step=0.005,
                max_settlement_step=0.0075, step_growth=1.5)
    return FootingSettings(**(base | kw))


def _run(comm, settings, state, out=None, **kw):
    observers = [HistoryCSV(out / "history.csv")] if out is not None else []
    return run_footing(comm, settings, _material(), state, observers=observers,
                       checkpoints=out, **kw)


def _csv(path):
    with path.open() as f:
        return list(csv.DictReader(f))


@pytest.mark.parametrize("D", [0.0, 100.0], ids=["plain", "second_gradient"])
def test_interrupted_and_continued_footing_equals_the_uninterrupted_one(comm, shared_tmp,
                                                                        iso_state, D):
    full, full_model, _ = _run(comm, _settings(D), iso_state, shared_tmp / "full")
    assert full["events"].sum() > 0 and len(set(full["d_s_over_B"][1:])) > 1  # events, growth
    out = shared_tmp / "cut"
    with pytest.raises(RunInterrupted) as stop:
        _run(comm, _settings(D), iso_state, out, interrupt_at_step=2)
    assert stop.value.step == 2 and stop.value.checkpoint == out / "checkpoint"
    assert len(stop.value.history["pressure"]) == 3  # rows 0..2
    comm.barrier()
    assert len(_csv(out / "history.csv")) == 3
    cont, model, _ = _run(comm, _settings(D), None, out, restart=out)
    assert len(cont["step"]) == len(full["step"]) > 5
    assert model.initial_motion == full_model.initial_motion  # kept in the checkpoint
    exact = comm.size == 1
    for key in full:
        if key == "wall_s":
            continue
        if exact or key in ("step", "newton_iterations", "attempts", "events"):
            np.testing.assert_array_equal(cont[key], full[key], err_msg=key)
        else:
            floor = Q0 if key in ("pressure", "force") else np.nanmax(np.abs(full[key]))
            np.testing.assert_allclose(cont[key], full[key], rtol=1e-10, atol=1e-10 * floor,
                                       err_msg=key)
    comm.barrier()
    a, b = _csv(shared_tmp / "full" / "history.csv"), _csv(out / "history.csv")
    assert len(a) == len(b) == len(full["step"])
    if exact:  # the files as written, every column but the wall time
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert {k: v for k, v in x.items() if k != "wall_s"} == {
                k: v for k, v in y.items() if k != "wall_s"}, i
    if exact:  # the end state itself: unknowns and material state
        np.testing.assert_array_equal(model.w.x.array, full_model.w.x.array)
        mat = model.operator.material  # the fields of buckled meso-structures are dead
        np.testing.assert_array_equal(mat.canonical_state(model.operator.state0),
                                      mat.canonical_state(full_model.operator.state0))


def test_a_checkpoint_of_another_run_is_refused(comm, shared_tmp, iso_state):
    out = shared_tmp / "run"
    with pytest.raises(RunInterrupted):
        _run(comm, _settings(100.0), iso_state, out, interrupt_at_step=1)
    with pytest.raises(ckpt.CheckpointError, match=r"another settings \(surcharge\): "
                                                   r"100000.0 in the checkpoint, 150000.0"):
        _run(comm, _settings(100.0, surcharge=1.5 * Q0), None, restart=out)
    with pytest.raises(ckpt.CheckpointError, match=r"another settings \(D\): 100.0 in the "
                                                   r"checkpoint, 50.0 in this run"):
        _run(comm, _settings(50.0), None, restart=out)
    with pytest.raises(ckpt.CheckpointError, match=r"another material \(phi_g\)"):
        run_footing(comm, _settings(100.0), H3DMaterial(default_parameters().with_overrides(
            orientations="turned:8x8x8+sym", substeps=1, phi_g=31.0)), None, restart=out)
    with pytest.raises(ckpt.CheckpointError, match="another initial"):
        _run(comm, _settings(100.0), None, restart=out, key_extra={"mesh_sha256": "0" * 64})
    with pytest.raises(ckpt.CheckpointError, match="holds no complete checkpoint"):
        _run(comm, _settings(100.0), None, restart=shared_tmp)
    # a checkpoint of a biaxial run is another run too
    from h3d_fenicsx.fem.biaxial import BiaxialSettings, run_biaxial

    other = shared_tmp / "biaxial"
    with pytest.raises(RunInterrupted):
        run_biaxial(comm, BiaxialSettings(nx=1, ny=2, confining_pressure=Q0,
                                    final_axial_strain=0.003), _material(),
                    iso_state, checkpoints=other, interrupt_at_step=1)
    with pytest.raises(ckpt.CheckpointError, match=r"another settings \("):
        _run(comm, _settings(100.0), None, restart=other)
    # another number of ranks (and the partition of the mesh, checked once it is built)
    copy = shared_tmp / "ranks"
    if comm.rank == 0:
        import shutil

        shutil.copytree(out, copy)
    comm.barrier()
    edit_checkpoint_meta(comm, copy / "checkpoint", n_ranks=7)
    with pytest.raises(ckpt.CheckpointError, match="n ranks: 7 in the checkpoint"):
        _run(comm, _settings(100.0), None, restart=copy)
    edit_checkpoint_meta(comm, copy / "checkpoint", n_ranks=comm.size, partition="0" * 64)
    with pytest.raises(ckpt.CheckpointError, match="another partition"):
        _run(comm, _settings(100.0), None, restart=copy)
    # a larger final settlement is a continuation, not another run
    more, _, _ = _run(comm, _settings(100.0, final_settlement=0.01), None, restart=out)
    assert np.isclose(more["s_over_B"][-1], 0.01) and more["step"][-1] >= 2


# -- the footing demo's checkpoints and --restart -------------------------------------------
DEMO_ARGS = ["--quick", "--cells-under", "1", "--final-settlement", "2", "--write-every", "0"]


def _demo(out, *args, env=None):
    command = [sys.executable, str(REPO / "demos" / "footing.py"), "--output", str(out),
               *DEMO_ARGS, *args]
    return subprocess.run(command, capture_output=True, text=True, timeout=600,
                          env={**os.environ, **(env or {})})


@pytest.mark.slow
@pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="mpi: runs the demo in a subprocess")
def test_footing_demo_interrupted_and_continued_equals_the_uninterrupted_run(tmp_path):
    full = _demo(tmp_path / "full")
    assert full.returncode == 0, full.stdout[-3000:] + full.stderr[-3000:]
    cut = _demo(tmp_path / "cut", env={"H3D_TEST_INTERRUPT_AT_STEP": "2"})
    assert cut.returncode == 3, cut.stdout[-3000:] + cut.stderr[-3000:]
    assert "stopped after step 2" in cut.stdout and "Traceback" not in cut.stderr
    line = next(x for x in cut.stdout.splitlines() if x.startswith("continue with: "))
    command = shlex.split(line.removeprefix("continue with: "))
    assert command[0] == "python" and command[-2:] == ["--restart", str(tmp_path / "cut")]
    rest = subprocess.run([sys.executable, *command[1:]], capture_output=True, text=True,
                          timeout=600, cwd=REPO)
    assert rest.returncode == 0, rest.stdout[-3000:] + rest.stderr[-3000:]
    assert "continuing from the checkpoint of step 2" in rest.stdout
    a, b = _csv(tmp_path / "full" / "history.csv"), _csv(tmp_path / "cut" / "history.csv")
    assert len(a) == len(b) == 5
    for i, (x, y) in enumerate(zip(a, b, strict=True)):
        assert {k: v for k, v in x.items() if k != "wall_s"} == {
            k: v for k, v in y.items() if k != "wall_s"}, i
    for name in ("summary.json", "load_settlement.csv", "fields_restart1.xdmf"):
        assert (tmp_path / "cut" / name).is_file(), name
    # a folder without a checkpoint, or another run's: exit 2 with one line naming it
    for folder, extra, message in [(tmp_path, [], "holds no complete checkpoint"),
                                   (tmp_path / "cut", ["--q0", "150"],
                                    "another settings (surcharge)")]:
        bad = _demo(tmp_path / "x", *extra, "--restart", str(folder))
        assert bad.returncode == 2, bad.stdout + bad.stderr
        last = bad.stdout.strip().splitlines()[-1]
        assert message in last and last.startswith("error: "), bad.stdout
        assert "Traceback" not in bad.stderr
