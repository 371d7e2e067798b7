"""Stopping a long FE run cleanly: at a committed step, with a checkpoint of it.

Shared by the runs that write checkpoints (:mod:`h3d_fenicsx.fem.triaxial`,
:mod:`h3d_fenicsx.fem.biaxial`): a signal asks the run to stop (:class:`StopRequest`);
every process acts on it at its next poll, inside a Newton solve or an event round
(the current step is abandoned and the last committed one restored), or after the
step, the checkpoint or the final output being written; the run writes a checkpoint of
the last committed step and raises :class:`RunInterrupted`.
"""

from __future__ import annotations

import shlex
import signal
import threading
from pathlib import Path

# The demos' options, shared with the other command lines (kept importable from here).
from h3d_fenicsx.cli import add_restart_arguments  # noqa: F401
from h3d_fenicsx.stepping import StopNow

__all__ = ["RunInterrupted", "StopNow", "StopRequest", "add_restart_arguments",
           "checkpoint_or_stop", "continue_command", "stop_hint"]


class RunInterrupted(RuntimeError):
    """The run stopped at a committed step on request (SIGINT, SIGTERM or the test hook).

    A checkpoint of that step and the outputs up to it are written.

    Attributes:
        checkpoint: The checkpoint folder.
        step: The last committed step.
    """

    def __init__(self, message: str, checkpoint: Path, step: int):
        super().__init__(message)
        self.checkpoint, self.step = checkpoint, step


class StopRequest:
    """SIGINT, SIGTERM and SIGUSR1 ask the run to stop; :meth:`poll` acts on it at once.

    The handler only notes the signal. :meth:`poll`, called where every process passes
    in lock-step (each residual evaluation of a Newton solve, each event round, see
    :meth:`h3d_fenicsx.fem.solver.LoadStepper.set_poll`), combines the notes of all
    processes (one ``allreduce``) and raises :class:`~h3d_fenicsx.stepping.StopNow` on
    every process if any was signalled: the current step is abandoned, the last
    committed one restored, and the run writes its checkpoint.

    What reaches the ranks (Open MPI 5/6, PRRTE): SIGUSR1 (and SIGUSR2) to ``mpirun``
    is forwarded to every rank. SIGTERM, SIGINT (Ctrl-C) and SIGHUP to ``mpirun`` are
    not forwarded: ``mpirun`` kills the ranks at once with SIGKILL, which no process
    can catch (no grace time, and no setting gives one); the run then continues from
    its last periodic checkpoint. A signal sent to the ranks themselves (``kill`` of
    the Python processes, a scheduler that signals them) reaches this handler.

    A second signal of the same kind stops at once (the default behaviour).

    Args:
        comm: The communicator whose processes stop together (default: world).
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGUSR1)

    def __init__(self, comm=None):
        self.requested = None
        self.comm = comm
        self._old = {}

    def _handler(self, signum, frame):
        if self.requested is not None:  # asked twice: stop now
            signal.signal(signum, self._old.get(signum, signal.SIG_DFL))
            signal.raise_signal(signum)
            return
        self.requested = signal.Signals(signum).name

    def asked(self) -> str | None:
        """The signal any process received (its name), or None; collective."""
        from mpi4py import MPI

        comm = self.comm if self.comm is not None else MPI.COMM_WORLD
        mine = signal.Signals[self.requested].value if self.requested else 0
        signum = comm.allreduce(mine, op=MPI.MAX)
        if signum and self.requested is None:
            self.requested = signal.Signals(signum).name  # as if it had come here too
        return signal.Signals(signum).name if signum else None

    def poll(self) -> None:
        """Raise :class:`~h3d_fenicsx.stepping.StopNow` on every process if any process
        was signalled (collective: call it where all processes pass together)."""
        why = self.asked()
        if why is not None:
            raise StopNow(why)

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for sig in self.SIGNALS:
                self._old[sig] = signal.signal(sig, self._handler)
        return self

    def arm(self) -> None:
        """Install the handlers again, where another library replaced them: gmsh's
        ``initialize`` sets SIGINT to its default action (measured: the ranks then die
        on SIGINT), so call this after reading or making a mesh with gmsh."""
        if self._old and threading.current_thread() is threading.main_thread():
            for sig in self.SIGNALS:
                signal.signal(sig, self._handler)

    def __exit__(self, *exc):
        for sig, old in self._old.items():
            signal.signal(sig, old)
        return False


def stop_hint() -> str:
    """How to stop this run with a checkpoint, for the start of its progress output."""
    import os

    ppid = os.getppid()
    try:
        parent = Path(f"/proc/{ppid}/comm").read_text().strip()
    except OSError:
        parent = ""
    if parent in ("mpirun", "mpiexec", "prterun", "orterun", "prte"):
        return (f"to stop with a checkpoint: kill -USR1 {ppid} (SIGUSR1 to mpirun; "
                "SIGTERM or Ctrl-C to mpirun kill the ranks at once: the run then "
                "continues from its last periodic checkpoint)")
    return f"to stop with a checkpoint: Ctrl-C, or kill -TERM (or -USR1) {os.getpid()}"


def continue_command(argv: list[str], output, ranks: int, program: str) -> str:
    """The command line that continues a run: ``argv`` without any ``--restart`` and
    with ``--restart OUTPUT``, under ``mpirun -n RANKS`` if it ran on several ranks."""
    kept, skip = [], False
    for a in argv:
        if skip:
            skip = False
        elif a == "--restart":
            skip = True
        elif not a.startswith("--restart="):
            kept.append(a)
    words = ["python", program, *kept, "--restart", str(output)]
    return (f"mpirun -n {ranks} " if ranks > 1 else "") + shlex.join(words)


def checkpoint_or_stop(comm, stop: StopRequest, step: int, save, *, every: int | None,
                       wall_s: float, since_saved_s: float,
                       interrupt_at_step: int | None = None) -> None:
    """After committed step ``step``: ``save()`` a checkpoint when one is due or a stop
    was asked for, then raise :class:`RunInterrupted` in the second case; the same on
    every rank (rank 0's clock decides when ``wall_s`` has passed).

    Args:
        comm: The communicator.
        stop: The run's :class:`StopRequest` (a signal asks to stop).
        step: The committed step.
        save: Writes the checkpoint (collective) and returns its folder.
        every: A checkpoint every N steps; None: every ``wall_s`` seconds.
        wall_s: See ``every``.
        since_saved_s: Seconds since the last checkpoint.
        interrupt_at_step: Test hook: stop after this step as if a signal came.
    """
    from mpi4py import MPI

    wants_stop = stop.requested is not None or step == interrupt_at_step
    due = step % every == 0 if every else since_saved_s >= wall_s
    flags = comm.allreduce(int(wants_stop) | 2 * int(due and comm.rank == 0), op=MPI.BOR)
    if flags:
        path = save()
        # a signal during the write: the checkpoint just written is that of this step
        why = stop.asked() or ("the test hook" if flags & 1 else None)
        if why is not None:
            raise RunInterrupted(f"stopped after step {step} on {why}", path, step)
