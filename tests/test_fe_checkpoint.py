"""Checkpoint and restart of FE runs: a continued run equals an uninterrupted one, bit for bit.

Runs serially and under ``mpirun -n 2`` (tests/run_suite.sh).
"""

import csv
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import edit_checkpoint_meta, require

dolfinx = require("dolfinx")
require("adios4dolfinx")

from mpi4py import MPI  # noqa: E402

from h3d_fenicsx.fem import checkpoint as ckpt  # noqa: E402
from h3d_fenicsx.fem.triaxial import RunInterrupted, TriaxialSettings, run_triaxial  # noqa: E402
from h3d_fenicsx.law.h3d import H3DMaterial  # noqa: E402
from h3d_fenicsx.law.parameters import default_parameters  # noqa: E402
from h3d_fenicsx.point.laboratory import isotropic_compression  # noqa: E402

P0 = 200e3
ORIENTATIONS = "turned:12x12x12+sym"


def _params(**kw):
    return default_parameters().with_overrides(orientations=ORIENTATIONS, **kw)


@pytest.fixture(scope="module")
def preload():
    return isotropic_compression(H3DMaterial(_params()), P0, 20).state


def _settings(mesh, out, **kw):
    # 2 % in 1e-3 steps with growth: buckling events, cut-free steps and growing
    # increments, so that the controller's state matters for the continuation.
    base = dict(mesh=mesh, confining_pressure=P0, final_axial_strain=0.02, axial_step=1e-3,
                max_axial_step=2e-3, step_growth=1.5, degree=1, quadrature_degree=1,
                output=out, write_every=4)
    base.update(kw)
    return TriaxialSettings(**base)


def _rows(path: Path) -> list[dict]:
    with path.open() as f:
        return list(csv.DictReader(f))


def _assert_same_history(a: Path, b: Path) -> None:
    """Every column but the wall time equal as written (17 significant digits)."""
    ra, rb = _rows(a), _rows(b)
    assert len(ra) == len(rb) > 5
    for i, (x, y) in enumerate(zip(ra, rb, strict=True)):
        for key in x:
            if key != "wall_s":
                assert x[key] == y[key], (i, key, x[key], y[key])


def _sync(comm, path):
    comm.barrier()
    return path


def test_interrupted_and_restarted_run_equals_the_uninterrupted_one(comm, small_mesh,
                                                                      shared_tmp, preload):
    full = run_triaxial(comm, _settings(small_mesh, shared_tmp / "full"), H3DMaterial(_params()),
                        initial_state=preload)[0]
    assert full["events"].sum() > 0 and len(set(full["d_eps_a"][1:])) > 1  # events, growth
    out = shared_tmp / "cut"
    with pytest.raises(RunInterrupted) as stop:
        run_triaxial(comm, _settings(small_mesh, out), H3DMaterial(_params()),
                     initial_state=preload, interrupt_at_step=5)
    assert stop.value.step == 5 and stop.value.checkpoint == out / "checkpoint"
    assert len(_rows(_sync(comm, out / "history.csv"))) == 6  # rows 0..5 kept
    run_triaxial(comm, _settings(small_mesh, out), H3DMaterial(_params()), restart=out)
    _assert_same_history(_sync(comm, shared_tmp / "full" / "history.csv"), out / "history.csv")
    # Interrupted twice (the second time in the continued run) and still the same.
    out2 = shared_tmp / "twice"
    for k in (3, 9):
        with pytest.raises(RunInterrupted):
            run_triaxial(comm, _settings(small_mesh, out2), H3DMaterial(_params()),
                         initial_state=preload, interrupt_at_step=k,
                         restart=out2 if k == 9 else None)
    run_triaxial(comm, _settings(small_mesh, out2), H3DMaterial(_params()), restart=out2)
    _assert_same_history(shared_tmp / "full" / "history.csv", _sync(comm, out2 / "history.csv"))


def _checkpointed_run(comm, mesh, out, preload, **kw):
    with pytest.raises(RunInterrupted):
        run_triaxial(comm, _settings(mesh, out, **kw), H3DMaterial(_params()),
                     initial_state=preload, interrupt_at_step=2)
    comm.barrier()
    return out / "checkpoint"


@pytest.mark.parametrize("change, message", [
    (dict(n_ranks=7), "n ranks"),
    (dict(state_layout="h3d-v0"), "state layout"),
    # the layout of the versions before the packed state (12 doubles per meso-structure)
    (dict(state_layout="h3d-v2: NX=9 (eps_v, strain, e0, V0), NF=12 (l1 l2 l3 d1 sA cA T1 d3 "
                        "sB cB T3 status)"), "state layout h3d-v2 of an earlier version"),
    (dict(mesh_sha256="0" * 64), "mesh sha256"),
    (dict(format=99), "format"),
])
def test_mismatched_checkpoint_is_refused(comm, small_mesh, shared_tmp, preload, change,
                                          message):
    out = shared_tmp / "run"
    folder = _checkpointed_run(comm, small_mesh, out, preload)
    edit_checkpoint_meta(comm, folder, **change)
    with pytest.raises(ckpt.CheckpointError, match=message):
        run_triaxial(comm, _settings(small_mesh, out), H3DMaterial(_params()), restart=out)


def test_other_parameters_or_mesh_are_refused(comm, small_mesh, shared_tmp, preload):
    out = shared_tmp / "run"
    _checkpointed_run(comm, small_mesh, out, preload)
    with pytest.raises(ckpt.CheckpointError,
                       match=r"another material \(phi_g\): 26.0 in the checkpoint, 31.0"):
        run_triaxial(comm, _settings(small_mesh, out), H3DMaterial(_params(phi_g=31.0)),
                     restart=out)
    with pytest.raises(ckpt.CheckpointError, match=r"another settings \(confining_pressure\)"):
        run_triaxial(comm, _settings(small_mesh, out, confining_pressure=2 * P0),
                     H3DMaterial(_params()), restart=out)
    other = small_mesh.parent / "cylinder_n3.msh"
    with pytest.raises(ckpt.CheckpointError, match="another mesh sha256"):
        run_triaxial(comm, _settings(other, out), H3DMaterial(_params()), restart=out)


def test_truncated_or_missing_checkpoint_is_refused(comm, small_mesh, shared_tmp, preload):
    out = shared_tmp / "run"
    folder = _checkpointed_run(comm, small_mesh, out, preload)
    with pytest.raises(ckpt.CheckpointError, match="no complete checkpoint"):
        run_triaxial(comm, _settings(small_mesh, out), H3DMaterial(_params()),
                     restart=shared_tmp)
    if comm.rank == 0:  # cut the data file of the BP folder in half
        data = sorted((folder / "state.bp").glob("data.*"))[0]
        data.write_bytes(data.read_bytes()[: data.stat().st_size // 2])
    comm.barrier()
    with pytest.raises(ckpt.CheckpointError, match="bytes, .* were written"):
        run_triaxial(comm, _settings(small_mesh, out), H3DMaterial(_params()), restart=out)
    if comm.rank == 0:
        (folder / "checkpoint.json").write_text('{"format": 1, "n_ranks"')
    comm.barrier()
    with pytest.raises(ckpt.CheckpointError, match="not readable"):
        run_triaxial(comm, _settings(small_mesh, out), H3DMaterial(_params()), restart=out)


def test_a_write_cut_short_leaves_the_previous_checkpoint(comm, small_mesh, shared_tmp, preload,
                                                          monkeypatch):
    """The two windows of a kill during a write: before the new checkpoint is complete, and
    between the two renames. (A real SIGKILL: tests/test_cli_restart.py.)"""
    out = shared_tmp / "run"
    folder = _checkpointed_run(comm, small_mesh, out, preload)
    before = json.loads((folder / "checkpoint.json").read_text())

    def killed(*args, **kwargs):
        raise KeyboardInterrupt("killed while writing the state")

    monkeypatch.setattr(ckpt, "_write_state", killed)
    with pytest.raises(KeyboardInterrupt):
        run_triaxial(comm, _settings(small_mesh, out), H3DMaterial(_params()), restart=out,
                     checkpoint_every=1)
    monkeypatch.undo()
    comm.barrier()
    assert (out / "checkpoint.new").is_dir()  # the incomplete one is left behind ...
    assert ckpt.find_checkpoint(out) == folder  # ... and the complete one is used
    assert json.loads((folder / "checkpoint.json").read_text()) == before
    # Killed between the renames: only checkpoint.old is complete.
    if comm.rank == 0:
        shutil.rmtree(out / "checkpoint.new")
        folder.rename(out / "checkpoint.old")
    comm.barrier()
    assert ckpt.find_checkpoint(out) == out / "checkpoint.old"
    hist = run_triaxial(comm, _settings(small_mesh, out), H3DMaterial(_params()),
                        restart=out)[0]
    assert hist["step"][-1] > before["step"] and np.isclose(hist["eps_a"][-1], 0.02)


def test_checkpoint_restores_the_committed_state_exactly(comm, small_mesh, shared_tmp, preload):
    """State (owned and ghost points), displacement and predictor read back as written:
    the averages of the restored state equal the checkpoint's last history row."""
    from h3d_fenicsx.fem.triaxial import TriaxialSpecimen

    out = shared_tmp / "run"
    with pytest.raises(RunInterrupted):
        run_triaxial(comm, _settings(small_mesh, out), H3DMaterial(_params()),
                     initial_state=preload, interrupt_at_step=4)
    comm.barrier()
    folder = ckpt.find_checkpoint(out)
    meta = ckpt.load_meta(folder)
    assert meta["step"] == 4 and meta["n_ranks"] == comm.size and meta["predictor_dt"] > 0
    spec = TriaxialSpecimen(comm, _settings(small_mesh, out), H3DMaterial(_params()))
    op = spec.operator
    pred = dolfinx.fem.Function(spec.V)
    ckpt.read_checkpoint(folder, comm, spec.mesh, {"displacement": spec.u, "predictor": pred},
                         op)
    assert np.all(np.isfinite(op.state0)) and np.array_equal(op.state0, op.state1)
    assert comm.allreduce(int(np.any(pred.x.array != 0)), op=MPI.MAX)
    row = meta["history"][-1]
    avg = spec.quantity_averages()
    assert avg["buckled_fraction"] > 0  # a state with events in it
    for name in ("void_ratio", "buckled_fraction", "mean_alpha_a"):
        assert avg[name] == row[f"avg_{name}"], name  # the same sums of the same numbers
    # The stress is recomputed from the state (not the kernel's last trial): round-off.
    r = spec.response()
    sigma_a = -r["reaction_z"] / spec.area
    assert sigma_a - P0 == pytest.approx(row["q"], rel=1e-12)
