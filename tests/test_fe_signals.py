"""Real signals to a running triaxial demo, at seeded random moments, and the continued
runs against one uninterrupted run: every history column but ``wall_s`` bit for bit.

What each signal must do (:class:`h3d_fenicsx.fem.run_control.StopRequest`):

* SIGUSR1 to ``mpirun`` (forwarded to every rank), and SIGTERM, SIGINT or SIGUSR1 to
  one rank or to a serial run: the run stops at once, in the step it is in, during
  the event loop, a checkpoint write or the final output, writes the checkpoint of
  the last committed step and exits 3 with the command that continues it;
* SIGTERM or SIGINT to ``mpirun``: Open MPI kills the ranks at once (SIGKILL, nothing
  can be written); the run continues from its last periodic checkpoint.

The moment: a seeded random delay after a chosen progress line (a committed step,
the test hook's marker inside a checkpoint write, the last step's line); the seed
and the moment are printed. Subprocesses, so serial only.
"""

import os
import random
import re
import shlex
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from conftest import REPO, assert_same_history, read_history, require

require("dolfinx")
require("adios4dolfinx")

from mpi4py import MPI  # noqa: E402

pytestmark = pytest.mark.skipif(MPI.COMM_WORLD.size > 1,
                                reason="mpi: runs the demo in subprocesses")

#: 8 load steps of the quick demo with growth (the controller's state matters), fields
#: every 3 steps and a checkpoint every 2 (a kill of mpirun continues from one).
ARGS = ["--quick", "--final-strain", "1.0", "--max-step", "0.2", "--write-every", "3",
        "--checkpoint-every", "2"]
SEED = int(os.environ.get("H3D_TEST_SEED", "20261219"))
#: Seconds the checkpoint hook holds a write open (a signal lands inside it).
PAUSE = 2.0


def _command(out, *extra, ranks=1):
    cmd = [sys.executable, str(REPO / "demos" / "triaxial.py"), *ARGS, "--output", str(out),
           *extra]
    return ["mpirun", "-n", str(ranks), *cmd] if ranks > 1 else cmd


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The uninterrupted runs on 1 and 2 ranks."""
    out = {}
    for ranks in (1, 2):
        path = tmp_path_factory.mktemp(f"ref{ranks}")
        r = subprocess.run(_command(path, ranks=ranks), capture_output=True, text=True,
                           timeout=600)
        assert r.returncode == 0, r.stdout + r.stderr
        out[ranks] = path
    return out


def _rank_pids(mpirun_pid: int) -> list[int]:
    """The Python processes that ``mpirun`` (prterun) started."""
    pids = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == mpirun_pid:
            pids.append(int(stat.parent.name))
    return sorted(pids)


def _trigger(moment: str, n_steps: int, step_s: float, rng: random.Random):
    """``(pattern of the line after which to signal, delay in s)`` for ``moment``;
    ``step_s`` is the mean wall time of a step of the uninterrupted run."""
    if moment == "step":  # inside the next step: its increment or its event loop
        k = rng.randint(3, n_steps - 2)  # after the first checkpoint (of step 2)
        return rf"^step +{k} ", rng.uniform(0.0, 0.9) * step_s
    if moment == "checkpoint":  # inside the second (paused) checkpoint write
        return r"h3d-test: checkpoint paused", rng.uniform(0.1, 0.8 * PAUSE)
    if moment == "final":  # after the last step: fields, plot, the last checkpoint
        return rf"^step +{n_steps} ", rng.uniform(0.0, 0.3) * step_s
    raise ValueError(moment)


def _interrupt(tmp_path, ranks, target, sig, moment, reference, rng):
    """Start the demo, send ``sig`` to ``target`` at ``moment``; ``(exit status, output)``."""
    rows = read_history(reference)
    n_steps = len(rows) - 1
    step_s = (float(rows[-1]["wall_s"]) - float(rows[1]["wall_s"])) / (n_steps - 1)
    pattern, delay = _trigger(moment, n_steps, step_s, rng)
    print(f"seed {SEED}: {signal.Signals(sig).name} to {target} ({ranks} rank(s)) "
          f"{delay:.2f} s after the line /{pattern}/")
    env = dict(os.environ)
    if moment == "checkpoint":
        env["H3D_TEST_CHECKPOINT_PAUSE"] = str(PAUSE)
    proc = subprocess.Popen(_command(tmp_path, ranks=ranks), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, env=env)
    lines, fired = [], threading.Event()

    def fire():
        if proc.poll() is not None:
            return
        if target == "mpirun" or ranks == 1:
            pids = [proc.pid]
        else:  # one rank, at random: the others learn of it at their next poll
            pids = [rng.choice(_rank_pids(proc.pid))]
        for pid in pids:
            os.kill(pid, sig)
        fired.set()

    timer = None
    for line in proc.stdout:
        lines.append(line)
        if timer is None and re.search(pattern, line):
            timer = threading.Timer(delay, fire)
            timer.start()
    proc.wait(timeout=600)
    if timer is not None:
        timer.join()
    output = "".join(lines)
    assert fired.is_set(), f"the run ended before the signal:\n{output}"
    return proc.returncode, output


def _continue(tmp_path, ranks, output: str):
    """Run the printed continue command (or, after a kill, the same with --restart)."""
    found = re.search(r"^continue with: (.*)$", output, re.M)
    if found:
        words = shlex.split(found.group(1))
        words[words.index("python")] = sys.executable
    else:
        words = _command(tmp_path, "--restart", str(tmp_path), ranks=ranks)
    r = subprocess.run(words, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    return r.stdout


#: (ranks, target, signal, moment): what reaches the ranks, at every kind of moment.
CASES = [
    (2, "mpirun", signal.SIGUSR1, "step"),
    (2, "rank", signal.SIGTERM, "step"),
    (1, "rank", signal.SIGINT, "step"),
    (2, "mpirun", signal.SIGTERM, "step"),
    pytest.param(2, "mpirun", signal.SIGUSR1, "checkpoint", marks=pytest.mark.slow),
    pytest.param(2, "rank", signal.SIGINT, "step", marks=pytest.mark.slow),
    pytest.param(2, "rank", signal.SIGTERM, "checkpoint", marks=pytest.mark.slow),
    pytest.param(2, "mpirun", signal.SIGUSR1, "final", marks=pytest.mark.slow),
    pytest.param(2, "mpirun", signal.SIGINT, "step", marks=pytest.mark.slow),
    pytest.param(1, "rank", signal.SIGTERM, "step", marks=pytest.mark.slow),
    pytest.param(1, "rank", signal.SIGUSR1, "checkpoint", marks=pytest.mark.slow),
    pytest.param(1, "rank", signal.SIGTERM, "final", marks=pytest.mark.slow),
]


@pytest.mark.parametrize("ranks, target, sig, moment", CASES)
def test_a_signal_at_a_random_moment_then_continue_equals_the_uninterrupted_run(
        reference, tmp_path, ranks, target, sig, moment, request):
    rng = random.Random(f"{SEED}:{request.node.callspec.id}")
    status, output = _interrupt(tmp_path, ranks, target, sig, moment, reference[ranks], rng)
    name = signal.Signals(sig).name
    killed = target == "mpirun" and sig != signal.SIGUSR1
    if killed:
        # mpirun kills the ranks at once: no message of theirs, the periodic
        # checkpoint stands (or, if none was written yet, nothing to continue)
        assert status != 0 and f"on {name}" not in output, output
        if not (tmp_path / "checkpoint").is_dir():
            pytest.skip("killed before the first checkpoint (the seed's moment)")
    else:
        assert status == 3, output
        stopped = re.search(rf"stopped after step (\d+) on {name}", output)
        assert stopped and "Traceback" not in output, output
        step = int(stopped.group(1))
        # the checkpoint is that of the last committed step, which history.csv ends with
        assert int(read_history(tmp_path)[-1]["step"]) == step
        print(re.search(r"^interrupted: .*$", output, re.M).group(0))
    out = _continue(tmp_path, ranks, output)
    assert "continuing from the checkpoint of step" in out, out
    assert_same_history(reference[ranks], tmp_path)


def test_stop_request_poll_raises_on_every_rank_only_when_signalled():
    """The poll is quiet until a signal comes, then raises StopNow naming it."""
    from h3d_fenicsx.fem.run_control import StopNow, StopRequest

    with StopRequest(MPI.COMM_WORLD) as stop:
        stop.poll()  # nothing asked: no exception
        os.kill(os.getpid(), signal.SIGUSR1)
        time.sleep(0.01)  # the handler runs between bytecodes
        with pytest.raises(StopNow) as raised:
            stop.poll()
    assert raised.value.why == "SIGUSR1"
    assert signal.getsignal(signal.SIGUSR1) is signal.SIG_DFL  # restored on exit


#: One elastic solve repeated with fresh factorisations on 2 ranks (run by mpirun).
_REPEAT_SCRIPT = r"""
import hashlib, sys
import numpy as np
from dolfinx import fem, mesh
from mpi4py import MPI
from h3d_fenicsx.fem.operator import MaterialOperator
from h3d_fenicsx.fem.solver import StepSolver
from h3d_fenicsx.law.elastic import LinearElastic

comm = MPI.COMM_WORLD
msh = mesh.create_box(comm, [[0, 0, 0], [1, 1, 2]], [6, 6, 12], mesh.CellType.tetrahedron)
V = fem.functionspace(msh, ("Lagrange", 2, (3,)))
du = fem.Function(V)
op = MaterialOperator(msh, LinearElastic(30e6, 0.3), du, quadrature_degree=2)
fdim = msh.topology.dim - 1
def on(z):
    return fem.locate_dofs_topological(
        V, fdim, mesh.locate_entities_boundary(msh, fdim, lambda x: np.isclose(x[2], z)))
top = fem.Function(V)
top.interpolate(lambda x: np.vstack([1e-4 * x[1], 0 * x[0], -1e-3 + 0 * x[0]]))
bcs = [fem.dirichletbc(np.zeros(3), on(0.0), V), fem.dirichletbc(top, on(2.0))]
solver = StepSolver(op, du, lambda v: 0, bcs, force_scale=1e4, linear_solver=sys.argv[1])
digests = set()
for _ in range(int(sys.argv[2])):
    solver.problem.solver.getKSP().getPC().reset()  # a new factorisation each time
    du.x.array[:] = 0.0
    assert solver.solve().converged
    local = hashlib.sha256(du.x.array[: V.dofmap.index_map.size_local * 3].tobytes())
    digests.add("".join(comm.allgather(local.hexdigest())))
if comm.rank == 0:
    print("distinct", len(digests))
"""


@pytest.mark.slow
def test_the_default_direct_solver_is_repeatable_bit_for_bit_on_two_ranks(tmp_path):
    """Fresh factorisations of one matrix give one solution with ``"mumps"`` (redundant
    on several ranks); distributed MUMPS is reported, not checked: its differences
    depend on the order in which messages arrive."""
    script = tmp_path / "repeat.py"
    script.write_text(_REPEAT_SCRIPT)
    found = {}
    for name in ("mumps", "mumps-distributed"):
        r = subprocess.run(["mpirun", "-n", "2", sys.executable, str(script), name, "8"],
                           capture_output=True, text=True, timeout=600,
                           env={**os.environ, "PYTHONPATH": str(REPO)})
        assert r.returncode == 0, r.stdout + r.stderr
        found[name] = int(re.search(r"distinct (\d+)", r.stdout).group(1))
    print(f"distinct solutions of 8 factorisations on 2 ranks: {found}")
    assert found["mumps"] == 1
