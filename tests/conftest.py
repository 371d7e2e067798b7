"""Shared fixtures.

The suite runs serially (``pytest tests``) and under MPI
(``mpirun -n 2 pytest tests``); tests that need DOLFINx are skipped where it is
not installed, so the kernel and driver tests run on any Python with Numba.

Where the FE stack must be there (the image: ``tests/run_suite.sh`` sets
``H3D_REQUIRE_FEM=1``), a skip would hide a broken install behind a green suite,
so there :func:`require` fails instead of skipping, every ``test_fe_*`` module must
collect tests, and the only skips allowed are those whose reason starts with
``"mpi:"`` (tests that run only serially or only under MPI) or ``"git:"`` (tests of the
back-to-back benchmark, which needs a git checkout with the reference commit).
"""

import gc
import importlib
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
MESHES = REPO / "meshes"
#: Set by tests/run_suite.sh: the FE stack must be installed, nothing may be skipped for it.
REQUIRE_FEM = os.environ.get("H3D_REQUIRE_FEM") == "1"


def require(module: str):
    """Import ``module``; skip the test (module) without it, or fail if H3D_REQUIRE_FEM=1."""
    if not REQUIRE_FEM:
        return pytest.importorskip(module)
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise RuntimeError(f"H3D_REQUIRE_FEM=1 but {module} does not import: {exc}") from exc


def assert_specimen_is_material_point(fe, mp, n_points, stepper):
    """The homogeneous FE specimen against the material-point driver, row for row (the
    same increments, no cut-back): they agree to about 1e-8 (the Newton tolerances of the
    two solves), so 1e-6 of the peak in q and 1e-6 in strain and void ratio leave room for
    round-off while any real difference shows; the same buckling events per point at
    every step."""
    import numpy as np

    assert stepper.n_failures == 0 and mp.cuts.sum() == 0
    np.testing.assert_allclose(fe["eps_a"], mp.eps_a, atol=1e-12)
    q_scale = np.abs(mp.q).max()
    assert np.abs(fe["q"] - mp.q).max() <= 1e-6 * q_scale
    assert np.abs(fe["eps_v"] - mp.eps_v).max() <= 1e-6
    assert np.abs(fe["avg_void_ratio"] - mp.e).max() <= 1e-6
    assert mp.events.sum() > 0
    np.testing.assert_array_equal(fe["events"], n_points * mp.events)


def assert_triaxial_histories_agree(par, ser, p0):
    """1 rank against all ranks: the same steps, Newton iterations and events, and the
    response to 1e-8 relative (absolute 1e-8 p0 for stresses near zero, q at the start)."""
    import numpy as np

    assert par["events"].sum() > 0
    for key in ("d_eps_a", "newton_iterations", "events", "event_rounds", "attempts"):
        np.testing.assert_array_equal(par[key], ser[key], err_msg=key)
    for key, floor in (("q", p0), ("p", p0), ("eps_v", 1e-4), ("avg_void_ratio", 1.0),
                       ("avg_buckled_fraction", 1.0)):
        np.testing.assert_allclose(par[key], ser[key], rtol=1e-8, atol=1e-8 * floor,
                                   err_msg=key)


def read_history(folder: Path) -> list[dict]:
    """The rows of ``folder/history.csv`` as written (strings)."""
    import csv

    with (folder / "history.csv").open() as f:
        return list(csv.DictReader(f))


def assert_same_history(reference: Path, run: Path) -> None:
    """Two runs' ``history.csv`` equal in every column but ``wall_s``, as written (bit for
    bit), with more than five rows."""
    ra, rb = read_history(reference), read_history(run)
    assert len(ra) == len(rb) > 5, (len(ra), len(rb))
    for i, (x, y) in enumerate(zip(ra, rb, strict=True)):
        diff = {k: (x[k], y[k]) for k in x if k != "wall_s" and x[k] != y[k]}
        assert not diff, (i, diff)


def edit_checkpoint_meta(comm, folder: Path, **changes) -> None:
    """Change entries of a checkpoint's ``checkpoint.json`` (rank 0; all ranks wait)."""
    import json

    if comm.rank == 0:
        path = folder / "checkpoint.json"
        data = json.loads(path.read_text())
        data.update(changes)
        path.write_text(json.dumps(data))
    comm.barrier()


def run_demo(output, *args, ranks=None, timeout=300):
    """Run ``demos/triaxial.py`` in a subprocess (under ``mpirun -n ranks`` if given)."""
    command = [sys.executable, str(REPO / "demos" / "triaxial.py"), "--output", str(output), *args]
    if ranks is not None:
        command = ["mpirun", "-n", str(ranks), *command]
    return subprocess.run(command, capture_output=True, text=True, timeout=timeout)


@pytest.fixture
def comm():
    mpi4py = pytest.importorskip("mpi4py")
    return mpi4py.MPI.COMM_WORLD


@pytest.fixture
def shared_tmp(comm):
    """A temporary folder that every rank sees (created by rank 0)."""
    path = tempfile.mkdtemp(prefix="h3d-test-") if comm.rank == 0 else None
    path = Path(comm.bcast(path, root=0))
    yield path
    comm.barrier()
    if comm.rank == 0:
        shutil.rmtree(path, ignore_errors=True)


@pytest.fixture
def small_mesh() -> Path:
    return MESHES / "cylinder_n2.msh"


def pytest_collection_modifyitems(config, items):
    """Mark the tests that need no MPI (kernel, parameters, drivers) as ``serial``.

    ``tests/run_suite.sh`` runs the ``test_fe_*`` modules again under
    ``mpirun -n 2`` and skips these there: they would only repeat themselves.
    """
    for item in items:
        if not item.path.name.startswith("test_fe_"):
            item.add_marker(pytest.mark.serial)
    if REQUIRE_FEM:
        collected = {item.path.name for item in items}
        empty = sorted(p.name for p in Path(__file__).parent.glob("test_fe_*.py")
                       if p.name not in collected)
        whole_suite = all(Path(a).resolve() == Path(__file__).parent for a in config.args)
        if empty and whole_suite and not config.getoption("keyword"):
            raise pytest.UsageError(f"H3D_REQUIRE_FEM=1 but no test collected from {empty}")


_SKIPPED: list[tuple[str, str]] = []
#: Skips that do not hide a broken FE install: a test that runs only serially or only
#: under MPI, and one that needs the git history of a checkout (the image has none).
ALLOWED_SKIPS = ("mpi:", "git:")


def pytest_runtest_logreport(report):
    # An expected failure (xfail, strict in this suite) is reported as skipped: it is a
    # failure that is known and checked, not a test left out.
    if report.skipped and not hasattr(report, "wasxfail"):
        reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else str(report.longrepr)
        _SKIPPED.append((report.nodeid, reason.removeprefix("Skipped: ")))


def pytest_sessionfinish(session, exitstatus):
    """With H3D_REQUIRE_FEM=1, a skip other than an ``mpi:`` or ``git:`` one fails the
    run."""
    bad = [(node, why) for node, why in _SKIPPED if not why.startswith(ALLOWED_SKIPS)]
    if REQUIRE_FEM and bad:
        for node, why in bad:
            print(f"\nH3D_REQUIRE_FEM=1: {node} was skipped ({why})")
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


@pytest.fixture(autouse=True)
def collective_garbage_collection():
    """Free PETSc objects on every rank at the same point.

    Destroying a parallel PETSc object (a MUMPS factorisation, say) is
    collective. Python's cyclic garbage collector runs at moments that differ
    between ranks, and would then destroy the solvers of a finished test on one
    rank while the other is inside a collective call of the next test: a
    deadlock. Under MPI the automatic collector is therefore off and every test
    ends with a collection on all ranks.
    """
    try:
        from mpi4py import MPI
    except ImportError:
        yield
        return
    world = MPI.COMM_WORLD
    if world.size > 1:
        gc.disable()
    yield
    if world.size > 1:
        world.barrier()
        gc.collect()
        world.barrier()
