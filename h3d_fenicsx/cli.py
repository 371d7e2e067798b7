"""Helpers shared by the command lines of the package and the demos.

``h3d-point`` (:mod:`h3d_fenicsx.point.cli`), ``h3d-calibrate`` and the demos use them
to refuse bad input the same way: one line naming the value and the allowed range,
before any work (exit status 2). The module imports neither DOLFINx nor MPI (rank-0
printing imports mpi4py when it is called without a communicator), so that the law
and material-point layers work without them, and a demo can check its options
before DOLFINx starts.

* parameters from options: :func:`parameters_from_cli` (the options are those of
  :func:`h3d_fenicsx.law.parameters.add_arguments`);
* output folders: :func:`check_writable_folder`;
* checkpoints and restart of the FE demos: :func:`add_restart_arguments`;
* printing on rank 0 only: :func:`rank0_print`;
* value checks: :func:`check_value`, :func:`check_positive`, :func:`check_count`.
"""

from __future__ import annotations

import argparse
import math
import os
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

from h3d_fenicsx.law import parameters as h3d_parameters

__all__ = [
    "add_restart_arguments",
    "check_count",
    "check_positive",
    "check_value",
    "check_writable_folder",
    "parameters_from_cli",
    "rank0_print",
]


# --------------------------------------------------------------------------------------
# Value checks
# --------------------------------------------------------------------------------------


def check_value(ok: bool, name: str, value, unit: str, rule: str,
                error: type[Exception] = ValueError) -> None:
    """Raise ``error`` naming ``name = value`` and ``rule`` unless ``value`` is finite and ``ok``.

    Args:
        ok: The verdict of the rule on ``value``.
        name: The option, as typed (without dashes).
        value: Its value, in the units of the option.
        unit: Appended to the value in the message, e.g. ``" kPa"`` (or ``""``).
        rule: What it must be, e.g. ``"finite and > 0"``.
        error: The exception class raised.
    """
    if not (math.isfinite(value) and ok):
        raise error(f"{name} = {value!r}{unit} is not allowed: it must be {rule}")


def check_positive(name: str, value, unit: str = "",
                   error: type[Exception] = ValueError) -> float:
    """``value`` as a float, checked finite and > 0 (else ``error`` naming it)."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise error(f"{name} = {value!r} is not a number") from None
    if not (math.isfinite(v) and v > 0.0):
        raise error(f"{name} = {value!r}{unit} is not allowed: it must be finite and > 0")
    return v


def check_count(name: str, value, error: type[Exception] = ValueError) -> int:
    """``value`` as an int, checked an integer >= 1 (else ``error`` naming it)."""
    if not (isinstance(value, int | np.integer) and value >= 1):
        raise error(f"{name} = {value!r} is not allowed: it must be an integer >= 1")
    return int(value)


# --------------------------------------------------------------------------------------
# Parameters from options
# --------------------------------------------------------------------------------------


def parameters_from_cli(args: argparse.Namespace) -> h3d_parameters.H3DParameters:
    """The 3D-H parameters of parsed command-line options, every failure a ``ValueError``.

    As :func:`h3d_fenicsx.law.parameters.from_args`, but a parameter file that is
    missing, a folder, unreadable, not UTF-8 text, not TOML or holds a bad value gives
    a one-line ``ValueError`` naming the file (and the bad value), never an ``OSError``
    or a decoding error. Shared by the command lines of the package.

    Args:
        args: Options added by :func:`h3d_fenicsx.law.parameters.add_arguments`.

    Raises:
        ValueError: A bad parameter file or value.
    """
    path = getattr(args, "params", None)
    if path and Path(path).is_dir():
        raise ValueError(f"parameter file {str(path)!r} is a folder, not a TOML file")
    try:
        return h3d_parameters.from_args(args)
    except (OSError, ValueError, TypeError) as exc:
        error = exc
    if path:  # is the file the culprit, or one of the options overriding it?
        try:
            h3d_parameters.H3DParameters.from_toml(path)
        except (OSError, ValueError, TypeError) as exc:
            raise ValueError(_parameter_file_message(str(path), exc)) from None
    raise ValueError(str(error)) from None


def _parameter_file_message(path: str, exc: Exception) -> str:
    if isinstance(exc, UnicodeDecodeError):
        return (f"parameter file {path!r} is not valid TOML: it is not UTF-8 text "
                f"({exc.reason} at byte {exc.start})")
    if isinstance(exc, OSError) and not isinstance(exc, FileNotFoundError):
        return f"parameter file {path!r} cannot be read: {exc.strerror or exc}"
    text = str(exc)
    return text if repr(path) in text else f"parameter file {path!r}: {text}"


# --------------------------------------------------------------------------------------
# Output folders, checkpoints and restart
# --------------------------------------------------------------------------------------


def check_writable_folder(folder: Path, what: str) -> None:
    """Create ``folder`` (and its parents) if needed and check a file can be written there.

    Args:
        folder: The folder.
        what: The option and value the folder comes from, for the message, e.g.
            ``"out = 'results/x'"``.

    Raises:
        ValueError: The folder cannot be created or written (the message names it).
    """
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".h3d-write-test-")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        why = ("a file is in the way" if isinstance(exc, FileExistsError | NotADirectoryError)
               else exc.strerror or exc)
        raise ValueError(f"{what} is not allowed: the folder {str(folder)!r} cannot be "
                         f"created or written ({why})") from None


def add_restart_arguments(parser: argparse.ArgumentParser, default_output: str) -> None:
    """``--output`` and the checkpoint options (``--checkpoint-every``,
    ``--checkpoint-minutes``, ``--restart``) of a demo whose run writes checkpoints."""
    parser.add_argument("--output", type=Path, default=None,
                        help=f"results folder [default: {default_output}, or the --restart "
                             "folder]")
    group = parser.add_argument_group("long runs: checkpoints and restart")
    group.add_argument("--checkpoint-every", type=int, default=None, metavar="N",
                       help="write a checkpoint every N load steps [default: every "
                            "--checkpoint-minutes of wall time]; one is always written at "
                            "the end, after a failure, and on a stop: SIGUSR1 to mpirun, or "
                            "SIGINT/SIGTERM/SIGUSR1 to the run's processes (SIGINT/SIGTERM "
                            "to mpirun kill the ranks at once: the run continues from its "
                            "last checkpoint)")
    group.add_argument("--checkpoint-minutes", type=float, default=10.0, metavar="M",
                       help="wall time between checkpoints when --checkpoint-every is not "
                            "given")
    group.add_argument("--restart", type=Path, default=None, metavar="DIR",
                       help="continue the run stored in the results folder DIR from its "
                            "last checkpoint (same mesh, parameters and number of ranks; the "
                            "final strain and the output cadence may change)")


# --------------------------------------------------------------------------------------
# Printing
# --------------------------------------------------------------------------------------


def rank0_print(comm=None) -> Callable[..., None]:
    """A print function that prints on rank 0 only (flushed).

    Args:
        comm: The communicator; default ``MPI.COMM_WORLD`` (mpi4py imported only then).
    """
    if comm is None:
        from mpi4py import MPI

        comm = MPI.COMM_WORLD

    def _print(*args, **kwargs):
        if comm.rank == 0:
            print(*args, **kwargs, flush=True)

    return _print
