"""Stopping a long FE run cleanly: at a committed step, with a checkpoint of it.

Shared by the runs that write checkpoints (:mod:`h3d_fenicsx.fem.triaxial`,
:mod:`h3d_fenicsx.fem.biaxial`): a signal asks the run to stop at the next committed
step; the run writes a checkpoint of that step and raises :class:`RunInterrupted`.
"""

from __future__ import annotations

import shlex
import signal
import threading
from pathlib import Path

# The demos' options, shared with the other command lines (kept importable from here).
from h3d_fenicsx.cli import add_restart_arguments  # noqa: F401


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
    """SIGINT, SIGTERM and SIGUSR1 ask the run to stop at the next committed step.

    SIGUSR1 is there for ``mpirun``: Open MPI's ``mpirun`` forwards SIGUSR1 (and SIGUSR2)
    to the ranks, while on SIGINT/SIGTERM it kills them. A second signal of the same
    kind stops at once (the default behaviour).
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGUSR1)

    def __init__(self):
        self.requested = None
        self._old = {}

    def _handler(self, signum, frame):
        if self.requested is not None:  # asked twice: stop now
            signal.signal(signum, self._old.get(signum, signal.SIG_DFL))
            signal.raise_signal(signum)
            return
        self.requested = signal.Signals(signum).name

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for sig in self.SIGNALS:
                self._old[sig] = signal.signal(sig, self._handler)
        return self

    def __exit__(self, *exc):
        for sig, old in self._old.items():
            signal.signal(sig, old)
        return False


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
        if flags & 1:
            why = stop.requested or "the test hook"
            raise RunInterrupted(f"stopped after step {step} on {why}", path, step)
