"""The one load-step controller of the package: cut-back, growth and the event loop.

The finite element solve (:class:`h3d_fenicsx.fem.solver.LoadStepper`) and the
material-point drivers (:class:`h3d_fenicsx.point.driver.PointDriver`) advance a
load parameter ``t`` in the same way, so that the two can be compared step for
step. They differ only in what one solve is, which they supply as a
:class:`SteppedProblem`; everything else is here:

* **Atomic steps.** A step from ``t`` to ``t + dt`` is the load increment, then the
  event loop of the material (commit the flagged events, re-equilibrate at the same
  load, repeat until no event is pending). Either all of it converges and stays
  committed, or the problem is restored to its state before the step and the step
  is retried with ``dt * cut``, down to ``dt_min`` (then :class:`StepFailure`). A
  non-converged state is never committed.
* **Growth.** After an easy step (at most ``easy_iterations`` Newton iterations at
  the first attempt; every committed step if ``easy_iterations`` is None) the
  increment grows by ``grow``, up to ``dt_max``.
* **Re-equilibration by continuation.** Buckling can make the stress jump so far
  that Newton cannot restore equilibrium at once (in a drained test the lateral
  stress may jump across the confining pressure). The out-of-balance of the
  committed state is then removed in committed fractions: first all of it, the
  fraction halved on failure and doubled again after a success, down to
  ``min_rest_fraction``. The continuation stops early, successfully, as soon as
  new events are pending, so that they are committed first.

The module needs only the standard library: no DOLFINx, no NumPy.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from typing import Any, Protocol


@dataclasses.dataclass
class Attempt:
    """Outcome of one solve of a :class:`SteppedProblem`.

    Attributes:
        converged: The solve converged (the problem has then committed its result).
        iterations: Newton iterations.
        evaluations: Evaluations of the material law (where the problem counts them).
        why: Why it failed (empty if it converged).
        residual_norms: Residual norms of the Newton iterations (where recorded).
    """

    converged: bool
    iterations: int = 0
    evaluations: int = 0
    why: str = ""
    residual_norms: list[float] = dataclasses.field(default_factory=list)


class SteppedProblem(Protocol):
    """What the controller needs of a problem (the FE specimen, a material point)."""

    def snapshot(self) -> Any:
        """The committed state, to :meth:`restore` after a failed step."""

    def restore(self, snapshot: Any) -> None:
        """Go back to a state taken by :meth:`snapshot`."""

    def solve_increment(self, t: float, dt: float) -> Attempt:
        """Solve the load increment from the committed state at ``t`` to ``t + dt``.

        A converged solve is committed by the problem before it returns.
        """

    def solve_rest(self, fraction: float) -> Attempt:
        """At the current load, remove ``fraction`` (in (0, 1]) of the out-of-balance
        of the committed state; commit if converged."""

    def pending_events(self) -> int:
        """Flagged, not yet committed events of the committed state (all ranks)."""

    def commit_events(self) -> int:
        """Commit the flagged events in place; return how many (all ranks)."""

    def commit_renewal(self) -> int:
        """Once per step, after its events: let the law regain what it regains (in
        place); return the number of points changed on all ranks (0: nothing to
        re-equilibrate; always 0 for the published law)."""

    def step_done(self, t: float, dt: float) -> None:
        """Called once a whole step (increment and event loop) is committed."""


class StopNow(Exception):
    """A stop was asked for (a signal): the current step is abandoned.

    Raised by a poll at a point that every process passes in lock-step (a residual
    evaluation, an event round), on every process at once. :meth:`StepController.try_step`
    restores the problem to its state before the step and lets it through, so the
    problem then holds the last committed step (the one a checkpoint must keep).

    Attributes:
        why: What asked for the stop (the signal's name).
    """

    def __init__(self, why: str = "a stop request"):
        super().__init__(f"stop requested ({why})")
        self.why = why


class StepFailure(RuntimeError):
    """A load step could not be completed even with the smallest increment.

    Attributes:
        t: Load parameter of the last committed state.
        dt: The last increment tried.
        why: Why its last attempt failed.
    """

    def __init__(self, message: str, t: float = float("nan"), dt: float = float("nan"),
                 why: str = ""):
        super().__init__(message)
        self.t, self.dt, self.why = t, dt, why


@dataclasses.dataclass
class StepInfo:
    """What one committed step took.

    Attributes:
        index: Step number (1 for the first step of a run).
        t: Load parameter at the end of the step.
        dt: The increment of the step.
        iterations: Newton iterations of the converged load-increment solve.
        total_iterations: All Newton iterations of the step: failed attempts and the
            re-equilibrations of the event loop included.
        evaluations: Evaluations of the law in the step, all attempts included (where the
            problem counts them).
        events: Events committed by the event loop.
        renewed: Points renewed after the events (laws with renewal; 0 otherwise).
        event_rounds: Commit/re-equilibrate rounds of the event loop.
        attempts: 1 + the number of cut-backs of the step.
        reequilibration_cuts: Halvings of the out-of-balance fraction in the event loop.
        residual_norms: Residual norms of the converged load-increment solve.
        wall: Wall time of the step (s), attempts included.
        why: Why the attempt failed (empty for a committed step).
    """

    index: int = 0
    t: float = 0.0
    dt: float = 0.0
    iterations: int = 0
    total_iterations: int = 0
    evaluations: int = 0
    events: int = 0
    renewed: int = 0
    event_rounds: int = 0
    attempts: int = 0
    reequilibration_cuts: int = 0
    residual_norms: list[float] = dataclasses.field(default_factory=list)
    wall: float = 0.0
    why: str = ""

    @property
    def cuts(self) -> int:
        """All halvings of the step: cut-backs and re-equilibration cuts."""
        return max(self.attempts - 1, 0) + self.reequilibration_cuts


class Timers(dict):
    """Accumulated wall time per phase (s)."""

    def add(self, name: str, seconds: float) -> None:
        self[name] = self.get(name, 0.0) + seconds


class Counters(dict):
    """Accumulated counts of work (constitutive updates, linear solves, bytes copied).

    Wall times on a shared machine are noisy; counts say what a scheme saves. Every
    count is kept in total under its name and, while :attr:`phase` is set (the step
    controller sets ``"increment"`` and ``"event loop"``), also under
    ``"<phase>: <name>"``.

    Attributes:
        phase: The phase the counts are attributed to ("" for none).
    """

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.phase = ""

    def add(self, name: str, n: int = 1) -> None:
        self[name] = self.get(name, 0) + n
        if self.phase:
            key = f"{self.phase}: {name}"
            self[key] = self.get(key, 0) + n


class StepController:
    """Adaptive stepping of a load parameter with cut-back, growth and the event loop.

    Args:
        problem: The :class:`SteppedProblem`.
        dt: First increment of the load parameter.
        dt_min: Smallest increment; a step that fails with it raises :class:`StepFailure`.
        dt_max: Largest increment (default ``dt``).
        grow: Factor on the increment after an easy step.
        cut: Factor on the increment after a failed attempt.
        easy_iterations: Newton iterations that count as easy (at the first attempt);
            None: every committed step is easy (the increment grows after each one).
        max_event_rounds: Rounds of the event loop allowed in one step; more fail it.
        min_rest_fraction: Smallest out-of-balance fraction of the re-equilibration.
        log: Receives a message for every failed attempt (e.g. print on rank 0).
        timers: Accumulates the wall time of the event loop under ``"event loop"``.
        counters: The problem's :class:`Counters`, if it counts its work: their phase is
            set to ``"increment"`` or ``"event loop"`` while those run.
    """

    def __init__(
        self,
        problem: SteppedProblem,
        dt: float,
        dt_min: float,
        dt_max: float | None = None,
        grow: float = 1.5,
        cut: float = 0.5,
        easy_iterations: int | None = 4,
        max_event_rounds: int = 50,
        min_rest_fraction: float = 0.5**12,
        log: Callable[[str], None] | None = None,
        timers: Timers | None = None,
        counters: Counters | None = None,
    ):
        if not (dt > 0 and dt_min > 0 and dt_min <= dt):
            raise ValueError(f"need 0 < dt_min <= dt, got dt = {dt}, dt_min = {dt_min}")
        if not 0.0 < cut < 1.0:
            raise ValueError(f"cut = {cut!r} must be in (0, 1)")
        if not grow >= 1.0:
            raise ValueError(f"grow = {grow!r} must be >= 1")
        if not 0.0 < min_rest_fraction <= 1.0:
            raise ValueError(f"min_rest_fraction = {min_rest_fraction!r} must be in (0, 1]")
        self.problem = problem
        self.dt = dt
        self.dt_min = dt_min
        self.dt_max = dt_max if dt_max is not None else dt
        self.grow = grow
        self.cut = cut
        self.easy_iterations = easy_iterations
        self.max_event_rounds = max_event_rounds
        self.min_rest_fraction = min_rest_fraction
        self.log = log or (lambda msg: None)
        self.timers = timers if timers is not None else Timers()
        self.counters = counters if counters is not None else Counters()
        #: Failed attempts (cut-backs) over the controller's life.
        self.n_failures = 0
        #: The committed steps of the last :meth:`run`.
        self.history: list[StepInfo] = []
        #: The increment the next step of :meth:`run` starts with.
        self.next_dt = dt
        #: Called at every event round (all processes in lock-step); raises
        #: :class:`StopNow` to abandon the step (see :meth:`try_step`). None: no polls.
        self.poll: Callable[[], None] | None = None

    # -- one attempt ------------------------------------------------------------------
    def try_step(self, t: float, dt: float, info: StepInfo | None = None) -> tuple[bool, StepInfo]:
        """One atomic attempt from ``t`` to ``t + dt``: the increment, then the event loop.

        On failure the problem is restored to its state before the attempt; so it is
        when a poll raises :class:`StopNow`, which is then raised again.

        Args:
            t: Load parameter of the committed state.
            dt: Increment.
            info: Record to fill (its cumulative counts are kept); default a new one.

        Returns:
            ``(ok, info)``; ``info.why`` says why a failed attempt failed.
        """
        info = info if info is not None else StepInfo()
        info.attempts += 1
        info.iterations = info.events = info.event_rounds = info.reequilibration_cuts = 0
        info.renewed = 0
        info.why = ""
        snap = self.problem.snapshot()
        try:
            self.counters.phase = "increment"
            att = self.problem.solve_increment(t, dt)
            self._count(info, att)
            info.iterations, info.residual_norms = att.iterations, att.residual_norms
            ok, info.why = att.converged, att.why
            if ok:
                t_ev = time.perf_counter()
                self.counters.phase = "event loop"
                ok = self._event_loop(info)
                self.timers.add("event loop", time.perf_counter() - t_ev)
        except StopNow:
            self.problem.restore(snap)
            raise
        finally:
            self.counters.phase = ""
        if ok:
            self.problem.step_done(t, dt)
        else:
            self.problem.restore(snap)
        return ok, info

    def _count(self, info: StepInfo, att: Attempt) -> None:
        info.total_iterations += att.iterations
        info.evaluations += att.evaluations
        self.counters.add("newton iterations", att.iterations)

    def _event_loop(self, info: StepInfo) -> bool:
        """Commit pending events and re-equilibrate at the same load, until none are left;
        then, once, the law's renewal (if it renews anything: re-equilibrate, and commit
        the events that brings, as before)."""
        if not self._commit_events(info):
            return False
        info.renewed = self.problem.commit_renewal()
        if info.renewed == 0:
            return True
        self.counters.add("renewals")
        if not self._reequilibrate(info):
            info.why = f"re-equilibration after the renewal: {info.why}"
            return False
        return self._commit_events(info)

    def _commit_events(self, info: StepInfo) -> bool:
        while (pending := self.problem.pending_events()) > 0:
            if self.poll is not None:
                self.poll()
            if info.event_rounds >= self.max_event_rounds:
                info.why = (f"event loop did not settle in {self.max_event_rounds} rounds "
                            f"({pending} events still pending)")
                return False
            info.events += self.problem.commit_events()
            info.event_rounds += 1
            self.counters.add("event rounds")
            if not self._reequilibrate(info):
                info.why = f"re-equilibration after events: {info.why}"
                return False
        return True

    def _reequilibrate(self, info: StepInfo) -> bool:
        """Remove the out-of-balance of the committed state in committed fractions."""
        remaining, size = 1.0, 1.0  # sums of powers of 2: exact
        while remaining > 0.0:
            f = min(size, remaining)
            att = self.problem.solve_rest(f / remaining)
            self._count(info, att)
            self.counters.add("re-equilibration solves")
            if not att.converged:
                info.reequilibration_cuts += 1
                if f <= self.min_rest_fraction:
                    info.why = (f"{att.why} with {f:.3g} of the out-of-balance, the smallest "
                                f"fraction allowed ({self.min_rest_fraction:.3g})")
                    return False
                size = f * 0.5
                continue
            remaining -= f
            if remaining > 0.0 and self.problem.pending_events() > 0:
                return True  # new events first: the caller commits them
            size = min(1.0, 2.0 * size)
        return True

    # -- a run ------------------------------------------------------------------------
    def run(self, t0: float, t1: float, on_step: Callable[[StepInfo], None] | None = None,
            first_index: int = 1) -> list[StepInfo]:
        """Advance the load parameter from ``t0`` to ``t1``, starting with ``self.dt``.

        After each committed step :attr:`next_dt` is the increment the next step starts
        with (what a checkpoint must keep to continue the run the same way).

        Args:
            t0, t1: Start and end of the load parameter.
            on_step: Called with the :class:`StepInfo` of every committed step; an
                exception raised there stops the run after that step.
            first_index: Number of the first step (a continued run goes on counting).

        Returns:
            The :class:`StepInfo` of the committed steps (also in :attr:`history`).

        Raises:
            StepFailure: A step failed with the smallest increment; the problem holds the
                last committed state.
            StopNow: A poll asked to stop; the problem holds the last committed state and
                :attr:`n_failures` is that of its end.
        """
        t, steps = t0, []
        self.history = steps
        dt = self.dt
        span = t1 - t0
        while t < t1 - 1e-12 * abs(span):
            dt = min(dt, self.dt_max, t1 - t)
            info = StepInfo(index=first_index + len(steps))
            wall0 = time.perf_counter()
            failures = self.n_failures
            while True:
                try:
                    ok, info = self.try_step(t, dt, info)
                except StopNow:
                    self.n_failures = failures  # as at the last committed step
                    raise
                if ok:
                    break
                self.n_failures += 1
                new_dt = dt * self.cut
                self.log(f"  step from t = {t:.6g} with dt = {dt:.3g} failed ({info.why}); "
                         f"retrying with dt = {new_dt:.3g}")
                if new_dt < self.dt_min * (1 - 1e-12):
                    raise StepFailure(
                        f"load step from t = {t:.6g} failed with the minimum increment "
                        f"dt = {dt:.3g} (dt_min = {self.dt_min:.3g}): {info.why}",
                        t=t, dt=dt, why=info.why)
                dt = new_dt
            t += dt
            info.t, info.dt, info.wall = t, dt, time.perf_counter() - wall0
            steps.append(info)
            easy = self.easy_iterations is None or (
                info.iterations <= self.easy_iterations and info.attempts == 1)
            if easy:
                dt *= self.grow
            self.next_dt = dt
            if on_step is not None:
                on_step(info)
        return steps
