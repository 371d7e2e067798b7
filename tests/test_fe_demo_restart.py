"""The demo's long-run features from the command line: SIGTERM, SIGKILL while a checkpoint is
written, ``--restart``, refused checkpoints. Subprocesses, so serial only (they start
``mpirun`` themselves where they need ranks)."""

import os
import signal
import subprocess
import sys
import time

import pytest
from conftest import REPO, assert_same_history, read_history, require

require("dolfinx")
require("adios4dolfinx")

from mpi4py import MPI  # noqa: E402

pytestmark = pytest.mark.skipif(MPI.COMM_WORLD.size > 1,
                                reason="mpi: runs the demo in subprocesses")

#: 12 load steps of the quick demo, with growth (so the controller's state matters).
ARGS = ["--quick", "--final-strain", "1.2", "--max-step", "0.2", "--write-every", "4"]


def _command(out, *extra, ranks=None):
    cmd = [sys.executable, str(REPO / "demos" / "triaxial.py"), *ARGS, "--output", str(out),
           *extra]
    return ["mpirun", "-n", str(ranks), *cmd] if ranks else cmd


def _run(out, *extra, ranks=None, env=None, timeout=300):
    return subprocess.run(_command(out, *extra, ranks=ranks), capture_output=True, text=True,
                          timeout=timeout, env={**os.environ, **(env or {})})


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The uninterrupted run, serial and on 2 ranks."""
    out = {}
    for ranks in (None, 2):
        path = tmp_path_factory.mktemp(f"ref{ranks or 1}")
        r = _run(path, ranks=ranks)
        assert r.returncode == 0, r.stdout + r.stderr
        assert "MiB" in r.stdout  # the checkpoint's size is printed
        out[ranks or 1] = path
    return out


def test_sigterm_stops_at_a_committed_step_and_the_restart_continues_exactly(reference,
                                                                             tmp_path):
    proc = subprocess.Popen(_command(tmp_path), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    deadline = time.time() + 240
    while time.time() < deadline:  # wait for a few committed steps
        if (tmp_path / "history.csv").is_file() and len(read_history(tmp_path)) >= 4:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=240)
    assert proc.returncode == 3, out + err
    assert "on SIGTERM" in out and "continue with:" in out and "--restart" in out
    assert "Traceback" not in out + err
    rows = len(read_history(tmp_path))
    assert 4 <= rows < len(read_history(reference[1]))
    r = _run(tmp_path, "--restart", str(tmp_path))
    assert r.returncode == 0, r.stdout + r.stderr
    assert f"continuing from the checkpoint of step {rows - 1}" in r.stdout
    assert_same_history(reference[1], tmp_path)


@pytest.mark.slow
def test_sigusr1_to_mpirun_stops_both_ranks_and_the_restart_continues_exactly(reference,
                                                                               tmp_path):
    proc = subprocess.Popen(_command(tmp_path, ranks=2), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 240
    while time.time() < deadline:
        if (tmp_path / "history.csv").is_file() and len(read_history(tmp_path)) >= 4:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGUSR1)  # mpirun forwards it to the ranks
    out, err = proc.communicate(timeout=240)
    assert proc.returncode != 0 and "on SIGUSR1" in out, out + err
    r = _run(tmp_path, "--restart", str(tmp_path), ranks=2)
    assert r.returncode == 0, r.stdout + r.stderr
    assert_same_history(reference[2], tmp_path)


@pytest.mark.slow
def test_test_hook_on_two_ranks(reference, tmp_path):
    r = _run(tmp_path, ranks=2, env={"H3D_TEST_INTERRUPT_AT_STEP": "5"})
    assert r.returncode != 0 and "stopped after step 5" in r.stdout, r.stdout + r.stderr
    r = _run(tmp_path, "--restart", str(tmp_path), ranks=2)
    assert r.returncode == 0, r.stdout + r.stderr
    assert_same_history(reference[2], tmp_path)
    # A checkpoint of 2 ranks is refused by 1 rank, naming the difference.
    r = _run(tmp_path, "--restart", str(tmp_path))
    assert r.returncode == 2 and "n ranks: 2 in the checkpoint, 1 in this run" in r.stdout


@pytest.mark.slow
def test_sigkill_while_writing_leaves_the_previous_checkpoint(reference, tmp_path):
    """Killed (SIGKILL) inside the second checkpoint write: the first one stands."""
    proc = subprocess.Popen(_command(tmp_path, "--checkpoint-every", "3"),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "H3D_TEST_CHECKPOINT_PAUSE": "60"})
    deadline = time.time() + 240
    marker = ""
    while time.time() < deadline and "checkpoint paused" not in marker:
        marker = proc.stderr.readline()
        assert marker or proc.poll() is None, "the demo ended before the pause"
    proc.kill()
    proc.communicate(timeout=60)
    assert (tmp_path / "checkpoint.new").is_dir()  # the write that was cut short
    r = _run(tmp_path, "--restart", str(tmp_path))
    assert r.returncode == 0, r.stdout + r.stderr
    assert "continuing from the checkpoint of step 3" in r.stdout
    assert_same_history(reference[1], tmp_path)


@pytest.mark.parametrize("extra, message", [
    (["--phi-g", "31"], "another material (phi_g): 26.0 in the checkpoint, 31.0 in this run"),
    (["--p0", "300"], "another settings (confining_pressure)"),
    (["--mesh", str(REPO / "meshes" / "cylinder_n3.msh")], "another mesh sha256"),
])
def test_mismatched_restart_exits_2_naming_the_difference(reference, tmp_path, extra,
                                                          message):
    r = _run(tmp_path, "--restart", str(reference[1]), *extra)
    last = r.stdout.strip().splitlines()[-1]
    assert r.returncode == 2 and message in last and "Traceback" not in r.stdout + r.stderr


def test_truncated_or_missing_checkpoint_exits_2(reference, tmp_path):
    import shutil

    shutil.copytree(reference[1], tmp_path / "run")
    data = sorted((tmp_path / "run" / "checkpoint" / "state.bp").glob("data.*"))[0]
    data.write_bytes(data.read_bytes()[:1000])
    r = _run(tmp_path / "run", "--restart", str(tmp_path / "run"))
    assert r.returncode == 2 and "truncated" in r.stdout.strip().splitlines()[-1], r.stdout
    r = _run(tmp_path / "none", "--restart", str(tmp_path / "none"))
    assert r.returncode == 2 and "holds no complete checkpoint" in r.stdout.strip().splitlines()[-1]
