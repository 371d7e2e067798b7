"""The one run loop of the FE specimens: a load parameter stepped from its start to its end.

A run is a specimen (:class:`Specimen`: the triaxial cylinder, the biaxial rectangle,
the footing's half layer), a load function (how the load parameter ``t`` sets the
boundary values of a step), the stepping settings (:class:`LoadSteps`) and what is
written as the run goes (the observers: :class:`HistoryCSV`, :class:`Progress`,
:class:`Fields`, :class:`HistoryPlot`, and :class:`Checkpoints`). :func:`run_loading`

1. continues from the checkpoint of ``checkpoints.restart`` (opened and checked against
   the run by :meth:`Checkpoints.open`, before the specimen is built), or runs the
   specimen's start (e.g. the isotropic stage) and records row 0;
2. steps ``t`` with the package's step controller
   (:class:`~h3d_fenicsx.fem.solver.LoadStepper`: cut-back, growth, the event loop);
   after every committed step it records the history row (the specimen's columns, the
   step's bookkeeping, the averages of the law's quantities), calls the observers and
   writes a checkpoint when one is due or a signal asked the run to stop
   (:func:`~h3d_fenicsx.fem.run_control.checkpoint_or_stop`);
3. always ends with the observers' ``finish`` (the last fields, the plot) and, unless it
   was interrupted, a checkpoint of its last committed step.

A continued run gives the same numbers as the uninterrupted one: the checkpoint keeps
the unknowns, the committed material state, the Newton predictor and the controller's
next increment and failure count (:mod:`h3d_fenicsx.fem.checkpoint`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from dolfinx import fem

from h3d_fenicsx.fem import checkpoint as ckpt
from h3d_fenicsx.fem.run_control import (
    RunInterrupted,
    StopNow,
    StopRequest,
    checkpoint_or_stop,
    stop_hint,
)
from h3d_fenicsx.fem.solver import LoadStepper, StepFailure, StepInfo, StepSolver, Timers

__all__ = [
    "Checkpoints",
    "Fields",
    "HistoryCSV",
    "HistoryPlot",
    "LoadSteps",
    "LoadingRun",
    "Observer",
    "Progress",
    "SOLVE_TIMERS",
    "Specimen",
    "WholeFunction",
    "restart_key",
    "run_loading",
]

#: The timers of the solves (:class:`~h3d_fenicsx.fem.solver.StepSolver`): constitutive
#: updates, assembly, and the linear solves with what else SNES does.
SOLVE_TIMERS = ("constitutive", "assembly", "linear solve and other")


def _finite(x) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


@dataclasses.dataclass(frozen=True)
class LoadSteps:
    """The stepping of the load parameter ``t`` from 0 to ``final`` (validated here).

    Attributes:
        final: The value of ``t`` at the end, in (0, ``largest_final``].
        first: The first increment, in (0, ``final``].
        minimum: The smallest increment before the run is declared failed, in
            (0, ``first``].
        maximum: The largest increment (None: ``first``), >= ``first``.
        growth: Factor on the increment after an easy step (1: fixed increments), >= 1.
        what: What ``t`` is, for the messages (e.g. ``"axial strain"``).
        parameter: The history column of ``t`` (its increment is ``d_<parameter>``).
        largest_final: The largest ``final`` allowed.

    Raises:
        ValueError: A value out of range, named with its allowed range.
    """

    final: float
    first: float
    minimum: float
    maximum: float | None = None
    growth: float = 1.5
    what: str = "axial strain"
    parameter: str = "eps_a"
    largest_final: float = 0.5

    def __post_init__(self) -> None:
        w = self.what
        checks = [
            (_finite(self.final) and 0 < self.final <= self.largest_final,
             f"final {w} = {self.final!r} must be in (0, {self.largest_final:g}]"),
            (_finite(self.first) and 0 < self.first <= self.final,
             f"{w} step = {self.first!r} must be in (0, final {w} = {self.final!r}]"),
            (_finite(self.minimum) and 0 < self.minimum <= self.first,
             f"minimum {w} step = {self.minimum!r} must be in (0, {w} step = {self.first!r}]"),
            (self.maximum is None or (_finite(self.maximum) and self.maximum >= self.first),
             f"maximum {w} step = {self.maximum!r} must be >= {w} step = {self.first!r}"),
            (_finite(self.growth) and self.growth >= 1.0,
             f"step growth = {self.growth!r} must be >= 1"),
        ]
        for ok, message in checks:
            if not ok:
                raise ValueError(message)

    @property
    def largest(self) -> float:
        """The largest increment."""
        return self.maximum or self.first

    def stepper(self, solver: StepSolver, unknowns: fem.Function,
                load: Callable[[float, float], None], log=None) -> LoadStepper:
        """The step controller of these settings on a specimen's solver."""
        return LoadStepper(solver, unknowns, load, dt=self.first, dt_min=self.minimum,
                           dt_max=self.largest, grow=self.growth, log=log)


class Specimen(Protocol):
    """What :func:`run_loading` needs of a specimen.

    Attributes:
        comm: The communicator.
        mesh: The mesh (read or built the same way by a continued run).
        operator: The :class:`~h3d_fenicsx.fem.operator.MaterialOperator`.
        solver: The step solver of the loading stage.
        unknowns: The committed totals the solver's increments are added to (the
            displacement, or the mixed function of a second-gradient specimen).
        timers: The run's timers (the solver's).
        columns: The specimen's history columns, in order (after ``step``).
    """

    comm: Any
    mesh: Any
    operator: Any
    solver: StepSolver
    unknowns: fem.Function
    timers: Timers
    columns: Sequence[str]

    def response(self) -> dict[str, float]:
        """The measures of the committed state (the reference of the rows: JSON numbers)."""

    def row(self, ref: dict[str, float]) -> dict[str, float]:
        """The specimen's history columns of the committed state, relative to ``ref``."""

    def quantity_averages(self) -> dict[str, float]:
        """Specimen averages of the law's per-point quantities."""

    def progress(self, row: dict) -> str:
        """The specimen's part of the progress line of a history row."""

    def displacement(self) -> fem.Function:
        """The committed displacement as a function of its own space (for the fields)."""

    def checkpoint_parts(self, predictor: bool) -> Any:
        """Named functions that hold the unknowns (or the Newton predictor, a function
        of the same space) in a checkpoint: an object with ``functions`` (name ->
        function), ``take(values)`` (copy the array of a function of the unknowns' space
        in, return ``functions``) and ``put(values)`` (copy back into such an array):
        :class:`WholeFunction`, or :class:`~h3d_fenicsx.fem.second_gradient.Parts`."""


class WholeFunction:
    """A function of one space as a checkpoint part of its own name (see
    :meth:`Specimen.checkpoint_parts`; the parts of a mixed function:
    :class:`~h3d_fenicsx.fem.second_gradient.Parts`)."""

    def __init__(self, space: fem.FunctionSpace, name: str):
        self.function = fem.Function(space, name=name)
        self.functions = {name: self.function}

    def take(self, values: np.ndarray) -> dict[str, fem.Function]:
        self.function.x.array[:] = values
        return self.functions

    def put(self, values: np.ndarray) -> None:
        values[:] = self.function.x.array


def restart_key(settings, names: Sequence[str], material, comm, **extra) -> dict:
    """What a continued run must share with its checkpoint: the settings ``names``, the
    material (parameters and state layout), the number of ranks, and ``extra`` (e.g. a
    mesh checksum or a description of the initial state), as JSON numbers and strings."""
    key = {"settings": {k: getattr(settings, k) for k in names},
           "material": json.loads(json.dumps(material.describe(), default=str)),
           "state_layout": material.state_layout, "n_ranks": comm.size}
    key.update(json.loads(json.dumps(extra, default=str)))
    return key


@dataclasses.dataclass
class LoadingRun:
    """The state of a run, as the observers and the caller see it.

    Attributes:
        specimen: The specimen.
        steps: The stepping settings.
        stepper: The step controller.
        ref: The reference response (the start of loading).
        rows: The history rows so far (those of a checkpoint first).
        columns: The history columns.
        t: The load parameter of the last committed step.
        step: The index of the last committed step.
        restarted_from: The checkpoint folder the run continued from, or None.
        log: The progress printer.
    """

    specimen: Specimen
    steps: LoadSteps
    stepper: LoadStepper
    ref: dict
    rows: list[dict]
    columns: list[str]
    t: float = 0.0
    step: int = 0
    restarted_from: Path | None = None
    log: Callable = print

    @property
    def history(self) -> dict[str, np.ndarray]:
        """The history as columns (name -> array)."""
        return {c: np.array([row[c] for row in self.rows], dtype=float) for c in self.columns}


class Observer:
    """What is written as a run goes; the methods do nothing unless overridden."""

    def start(self, run: LoadingRun) -> None:
        """Once the run has its first rows (row 0, or the rows of its checkpoint)."""

    def row(self, run: LoadingRun, row: dict, info: StepInfo) -> None:
        """After the row of every committed step."""

    def finish(self, run: LoadingRun) -> None:
        """At the end of the run: done, collapsed or interrupted."""


class HistoryCSV(Observer):
    """``history.csv``: one row per committed step, flushed after each (rank 0)."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.writer = None

    def start(self, run: LoadingRun) -> None:
        from h3d_fenicsx.fem.output import HistoryWriter

        self.writer = HistoryWriter(self.path, run.columns, run.specimen.comm, rows=run.rows)

    def row(self, run: LoadingRun, row: dict, info: StepInfo) -> None:
        self.writer.append(row)


class Progress(Observer):
    """One line per committed step (through ``run.log``), with the time left estimated
    from the progress of the load parameter since the start of this run."""

    def start(self, run: LoadingRun) -> None:
        self._t0, self._wall0 = run.t, time.perf_counter()

    def row(self, run: LoadingRun, row: dict, info: StepInfo) -> None:
        elapsed = time.perf_counter() - self._wall0
        done = info.t - self._t0
        left = elapsed / done * (run.steps.final - info.t) if done > 0 else float("nan")
        run.log(f"step {info.index:4d}  {run.specimen.progress(row)}  newton "
                f"{info.iterations:2d}  d_{run.steps.parameter} {info.dt:.2e}  events "
                f"{info.events:4d}  wall {row['wall_s']:7.1f} s  left ~{left:6.0f} s")


class Fields(Observer):
    """XDMF fields (:class:`~h3d_fenicsx.fem.output.FieldWriter`): at the start, every
    ``every`` steps (0: none between) and at the end, at the times of the load column.

    A continued run writes a file of its own (the file of a run that was killed may be
    left unreadable for appending): ``fields_restart1.xdmf``, ``fields_restart2.xdmf``, ...

    Args:
        folder: The results folder.
        every: Fields every N steps.
    """

    def __init__(self, folder: Path, every: int):
        self.folder, self.every = Path(folder), every
        self.writer = self.u = None

    def _name(self, run: LoadingRun) -> str:
        if run.restarted_from is None:
            return "fields.xdmf"
        comm, n = run.specimen.comm, 1
        while comm.bcast((self.folder / f"fields_restart{n}.xdmf").exists()
                         if comm.rank == 0 else None, root=0):
            n += 1
        return f"fields_restart{n}.xdmf"

    def _write(self, run: LoadingRun, final: bool = False) -> None:
        spec = run.specimen
        current = spec.displacement()
        if current is not self.u:  # a copy (the displacement part of a mixed function)
            self.u.x.array[:] = current.x.array
        t = run.rows[-1][run.steps.parameter] + 0.0  # not -0.0
        self.writer.write_final(t) if final else self.writer.write(t)

    def start(self, run: LoadingRun) -> None:
        from h3d_fenicsx.fem.output import FieldWriter

        self.u = run.specimen.displacement()
        self.writer = FieldWriter(self.folder / self._name(run), run.specimen.operator, self.u)
        self._write(run)

    def row(self, run: LoadingRun, row: dict, info: StepInfo) -> None:
        if self.every and info.index % self.every == 0:
            self._write(run)

    def finish(self, run: LoadingRun) -> None:
        if self.writer is not None:
            self._write(run, final=True)
            self.writer.close()


class HistoryPlot(Observer):
    """``history.png`` at the end (:func:`~h3d_fenicsx.fem.output.plot_history`; rank 0)."""

    def __init__(self, path: Path, title: str):
        self.path, self.title = Path(path), title

    def finish(self, run: LoadingRun) -> None:
        from h3d_fenicsx.fem.output import plot_history

        history = run.history
        if run.specimen.comm.rank == 0 and len(run.rows) > 1:
            plot_history(self.path, {c: history[c] for c in
                                     ("eps_a", "q", "p", "eps_v", "avg_void_ratio")
                                     if c in history}, title=self.title)


@dataclasses.dataclass
class Checkpoints:
    """Checkpoints of a run and its continuation (:mod:`h3d_fenicsx.fem.checkpoint`).

    Attributes:
        folder: The results folder to write checkpoints into (``folder/checkpoint``);
            None: none (signals then keep their usual meaning: Ctrl-C stops at once).
        restart: A results folder whose newest checkpoint the run continues from: it
            must have the same ``key`` (and, once the specimen is built, the same
            partition of the mesh), or :class:`~h3d_fenicsx.fem.checkpoint.CheckpointError`.
        every: A checkpoint every N committed steps; None: every ``wall_s`` seconds.
            One is always written at the end (also after a collapse or an interruption).
        wall_s: See ``every``.
        key: What a continued run must share with its checkpoint (:func:`restart_key`).
        interrupt_at_step: Test hook: behave as if SIGTERM arrived during this step.
    """

    folder: Path | None = None
    restart: Path | None = None
    every: int | None = None
    wall_s: float = 600.0
    key: dict = dataclasses.field(default_factory=dict)
    interrupt_at_step: int | None = None

    def __post_init__(self):
        #: The checkpoint opened by :meth:`open` (folder, JSON part), or None.
        self.meta = self.found = None
        #: ``time.perf_counter()`` at the last checkpoint (or the start of the stepping).
        self._saved_step, self.saved_wall, self._parts = None, time.perf_counter(), None

    def open(self, comm) -> dict | None:
        """Check the checkpoint of ``restart`` against ``key`` (before any work); its
        JSON part, or None without ``restart``."""
        if self.restart is not None and self.meta is None:
            self.found, self.meta = ckpt.open_checkpoint(self.restart, comm, self.key)
        return self.meta

    def _functions(self, run: LoadingRun):
        if self._parts is None:
            spec = run.specimen
            self._parts = (spec.checkpoint_parts(False), spec.checkpoint_parts(True))
            self.key = dict(self.key, partition=ckpt.partition_fingerprint(spec.mesh))
        return self._parts

    def read(self, run: LoadingRun) -> None:
        """Continue from the checkpoint opened by :meth:`open`: the unknowns, the
        material state, the predictor, the controller's state and the rows so far."""
        spec, meta, stepper = run.specimen, self.meta, run.stepper
        unknowns, predictor = self._functions(run)
        ckpt.check_compatible(meta, {"partition": self.key["partition"]})
        has_pred = bool(meta.get("predictor_dt"))
        functions = unknowns.functions | (predictor.functions if has_pred else {})
        ckpt.read_checkpoint(self.found, spec.comm, spec.mesh, functions, spec.operator)
        unknowns.put(spec.unknowns.x.array)
        spec.unknowns.x.scatter_forward()
        spec.solver.du.x.array[:] = 0.0
        if has_pred:
            values = np.zeros_like(spec.unknowns.x.array)
            predictor.put(values)
            stepper.problem.previous = (values, meta["predictor_dt"])
        stepper.dt, stepper.n_failures = meta["next_dt"], meta["n_failures"]
        run.ref, run.rows, run.t, run.step = meta["ref"], list(meta["history"]), meta["t"], \
            meta["step"]
        run.restarted_from, self._saved_step = self.found, meta["step"]

    def write(self, run: LoadingRun) -> Path:
        """A checkpoint of the last committed step (collective); its folder."""
        t0 = time.perf_counter()
        spec, stepper = run.specimen, run.stepper
        unknowns, predictor = self._functions(run)
        prev = stepper.problem.previous
        data = dict(self.key, t=run.t, step=run.step, next_dt=stepper.next_dt,
                    n_failures=stepper.n_failures,
                    predictor_dt=prev[1] if prev is not None else None, ref=run.ref,
                    history=run.rows)
        functions = unknowns.take(spec.unknowns.x.array) | (predictor.take(prev[0])
                                                            if prev else {})
        path, size = ckpt.write_checkpoint(self.folder, spec.comm, spec.mesh, functions,
                                           spec.operator, data)
        self._saved_step, self.saved_wall = run.step, time.perf_counter()
        spec.timers.add("checkpoint", time.perf_counter() - t0)
        run.log(f"checkpoint of step {run.step} written to {path} ({size / 2**20:.1f} MiB, "
                f"{time.perf_counter() - t0:.1f} s)")
        return path

    def after_step(self, run: LoadingRun, stop: StopRequest) -> None:
        """A checkpoint when one is due or a stop was asked for (then RunInterrupted)."""
        if self.folder is None:
            return
        checkpoint_or_stop(run.specimen.comm, stop, run.step, lambda: self.write(run),
                           every=self.every, wall_s=self.wall_s,
                           since_saved_s=time.perf_counter() - self.saved_wall,
                           interrupt_at_step=self.interrupt_at_step)

    def at_end(self, run: LoadingRun) -> None:
        """The checkpoint of the last committed step, unless it is written already."""
        if self.folder is not None and self._saved_step != run.step:
            self.write(run)


def run_loading(specimen: Specimen, load: Callable[[float, float], None], steps: LoadSteps,
                checkpoints: Checkpoints | None = None, observers: Sequence[Observer] = (),
                *, start: Callable[[], dict], log: Callable | None = None,
                started: float | None = None) -> LoadingRun:
    """Step the load parameter of ``specimen`` from its start to ``steps.final``.

    Args:
        specimen: The specimen (built; a continued run reads its checkpoint into it).
        load: ``load(t_a, t_b)`` sets the boundary values of the step from ``t_a`` to
            ``t_b`` (the Dirichlet increments of the Newton unknown and the loads at
            ``t_b``; see :class:`~h3d_fenicsx.fem.solver.SpecimenStep`).
        steps: The stepping settings.
        checkpoints: Checkpoints and the continuation (:meth:`Checkpoints.open` is
            called here if the caller has not); None: neither.
        observers: What is written as the run goes (a :class:`Progress` line is added
            when ``log`` is given).
        start: The start of the specimen (e.g. the isotropic stage); returns the
            reference response (:meth:`Specimen.response`). Not called when continuing.
        log: Progress printer (rank 0), default silent.
        started: ``time.perf_counter()`` at the start of the run (default now): the
            origin of the ``wall_s`` column and of the ``setup`` timer.

    Returns:
        The :class:`LoadingRun` (``history``, ``rows``, ``specimen``, ``stepper``).

    Raises:
        StepFailure: The start or a step failed; the outputs so far are written.
        RunInterrupted: A signal (or the test hook) stopped the run at a committed step,
            after a checkpoint of it.
        CheckpointError: ``checkpoints.restart`` holds no usable checkpoint for this run.
        Both of the first two carry ``history`` and ``specimen``.
    """
    started = time.perf_counter() if started is None else started
    observers = [*observers, *([Progress()] if log is not None else [])]
    log = log or (lambda *a, **k: None)
    spec = specimen
    if checkpoints is not None:
        checkpoints.open(spec.comm)  # a checkpoint of another run is refused before any work
    columns = ["step", *spec.columns, "newton_iterations", f"d_{steps.parameter}", "attempts",
               "event_rounds", "events", "reequilibration_cuts", "wall_s",
               *(f"avg_{k}" for k in spec.operator.material.quantity_names)]
    run = LoadingRun(spec, steps, steps.stepper(spec.solver, spec.unknowns, load, log=log),
                     {}, [], columns, log=log)
    # Signals stop the run only when there is a checkpoint to write (else Ctrl-C stops at
    # once, as usual). A signal is only noted; every process polls at each Newton residual
    # and event round, together: the current step is abandoned, the last committed
    # one restored and written (a signal during the start acts at the first poll).
    writes = checkpoints is not None and checkpoints.folder is not None
    with StopRequest(spec.comm) if writes else contextlib.nullcontext() as stop:
        wall0 = _begin(run, checkpoints, start, started)
        _each(spec, observers, "start", run)

        def on_step(info: StepInfo) -> None:
            row = _row(run, info, wall0, started)
            run.rows.append(row)
            run.t, run.step = info.t, info.index
            _each(spec, observers, "row", run, row, info)
            if checkpoints is not None:
                checkpoints.after_step(run, stop)

        failure = None
        t_run = time.perf_counter()
        if writes:
            checkpoints.saved_wall = t_run  # the wall-time cadence starts with the stepping
            run.stepper.set_poll(stop.poll)
            log(stop_hint())
        try:
            run.stepper.run(run.t, steps.final, on_step=on_step, first_index=run.step + 1)
        except (StepFailure, RunInterrupted, StopNow) as exc:
            failure = exc
        finally:
            spec.timers.add("load stepping", time.perf_counter() - t_run)
            _each(spec, observers, "finish", run)
        if writes and not isinstance(failure, RunInterrupted):
            checkpoints.at_end(run)  # the end of the run, or its last committed step
            why, where = (failure.why, f" (step {run.step + 1} abandoned)") \
                if isinstance(failure, StopNow) else (None, "")
            if failure is None:  # a signal after the last step: the outputs are complete
                why, where = stop.asked(), " (the last step)"
            if why is not None:
                failure = RunInterrupted(f"stopped after step {run.step} on {why}{where}",
                                         Path(checkpoints.folder) / ckpt.NAME, run.step)
    if failure is not None:
        failure.history, failure.specimen = run.history, spec
        raise failure
    return run


def _begin(run: LoadingRun, checkpoints: Checkpoints | None, start: Callable[[], dict],
           started: float) -> float:
    """The start of the specimen, or the continuation from its checkpoint; the wall time
    of the run before this process (the ``wall_s`` of the last row continued from)."""
    spec = run.specimen
    if checkpoints is None or checkpoints.meta is None:
        run.ref = start()
        wall0 = 0.0
        run.rows.append(_row(run, None, wall0, started))
    else:
        checkpoints.read(run)
        wall0 = run.rows[-1]["wall_s"]
        run.log(f"continuing from the checkpoint of step {run.step} in "
                f"{run.restarted_from} ({run.steps.what} "
                f"{100 * run.rows[-1][run.steps.parameter]:.4g} %)")
    solving = sum(spec.timers.get(k, 0.0) for k in SOLVE_TIMERS)  # of the start
    spec.timers.add("setup", time.perf_counter() - started - solving)
    return wall0


def _row(run: LoadingRun, info: StepInfo | None, wall0: float, started: float) -> dict:
    """The history row of the committed state after the step ``info`` (None: the start)."""
    spec = run.specimen
    row = {"step": info.index if info else 0, **spec.row(run.ref),
           "newton_iterations": info.iterations if info else 0,
           f"d_{run.steps.parameter}": info.dt if info else 0.0,
           "attempts": info.attempts if info else 0,
           "event_rounds": info.event_rounds if info else 0,
           "events": info.events if info else 0,
           "reequilibration_cuts": info.reequilibration_cuts if info else 0,
           "wall_s": wall0 + time.perf_counter() - started}
    row.update({f"avg_{k}": v for k, v in spec.quantity_averages().items()})
    return row


def _each(spec: Specimen, observers: Sequence[Observer], method: str, *args) -> None:
    """Call ``method`` of every observer; the time counts as output."""
    t0 = time.perf_counter()
    for observer in observers:
        getattr(observer, method)(*args)
    spec.timers.add("output", time.perf_counter() - t0)
