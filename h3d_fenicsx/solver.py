"""Newton (PETSc SNES) solution of a load step and adaptive load stepping.

:class:`StepSolver` wraps DOLFINx 0.11's SNES-based
:class:`dolfinx.fem.petsc.NonlinearProblem` around the residual of a
:class:`~h3d_fenicsx.operator.MaterialOperator`, with the material update
called before every residual assembly. ``NonlinearProblem.solve`` neither
raises on divergence nor restores ``du``: :meth:`StepSolver.solve` therefore
checks the SNES and KSP converged reasons itself and accepts only
residual-norm convergence (step-norm convergence is switched off).

:class:`LoadStepper` drives a load parameter from ``t0`` to ``t1`` in steps
that are cut back on failure and grown after easy steps. A step is atomic:
the load increment, then the event loop of the material (commit flagged
events, re-equilibrate at the same load, repeat) either all converge and are
committed, or the displacement, the material state and the stress coefficient
are restored to the last converged state and the step is retried smaller.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence

import numpy as np
import ufl
from dolfinx import fem
from dolfinx.fem.petsc import (
    NonlinearProblem,
    apply_lifting,
    assemble_jacobian,
    assemble_vector,
    set_bc,
)
from petsc4py import PETSc

from h3d_fenicsx.operator import MaterialOperator, mandel_strain

#: SNES reasons accepted as convergence: the residual norm, absolute or relative.
ACCEPTED_REASONS = (
    PETSc.SNES.ConvergedReason.CONVERGED_FNORM_ABS,
    PETSc.SNES.ConvergedReason.CONVERGED_FNORM_RELATIVE,
)


def reason_name(reason: int, kind=PETSc.SNES.ConvergedReason) -> str:
    """The PETSc name of a converged reason code."""
    for name in dir(kind):
        if not name.startswith("_") and getattr(kind, name) == reason:
            return name
    return str(reason)


class StepFailure(RuntimeError):
    """A load step could not be completed even with the smallest increment."""


@dataclasses.dataclass
class SolveResult:
    """Outcome of one SNES solve."""

    converged: bool
    iterations: int
    reason: int
    ksp_reason: int
    residual_norms: list[float]

    def describe(self) -> str:
        return (
            f"SNES {reason_name(self.reason)} after {self.iterations} iterations, "
            f"KSP {reason_name(self.ksp_reason, PETSc.KSP.ConvergedReason)}"
        )


class Timers(dict):
    """Accumulated wall time per phase (s)."""

    def add(self, name: str, seconds: float) -> None:
        self[name] = self.get(name, 0.0) + seconds


class StepSolver:
    """SNES solver of the equilibrium of one load step.

    Unknown: the displacement increment ``du`` of the step; the committed
    displacement is ``u``. The residual is
    ``F(du; v) = int sigma(eps(du)) : eps(v) dx - external(v)``.

    Args:
        operator: The material operator (owns ``du``'s stress).
        du: Displacement increment (Newton unknown).
        external: ``external(v)`` returns the UFL work of the external loads.
        bcs: Dirichlet conditions on ``du`` (values = increments of the step).
        force_scale: A typical nodal force norm (N); the absolute residual
            tolerance is ``atol * force_scale``, so tolerances follow the load.
        rtol: Relative residual tolerance.
        atol: Absolute residual tolerance relative to ``force_scale``.
        max_it: Newton iterations allowed per solve.
        prefix: PETSc options prefix (unique per solver).
        linear_solver: ``"mumps"`` (default, parallel direct LU) or
            ``"petsc"`` (serial only).
    """

    def __init__(
        self,
        operator: MaterialOperator,
        du: fem.Function,
        external: Callable,
        bcs: Sequence[fem.DirichletBC],
        force_scale: float,
        rtol: float = 1e-9,
        atol: float = 1e-10,
        max_it: int = 25,
        prefix: str = "h3d_",
        linear_solver: str = "mumps",
        timers: Timers | None = None,
    ):
        if not force_scale > 0:
            raise ValueError(f"force_scale = {force_scale} must be > 0")
        self.operator = operator
        self.du = du
        self.timers = timers if timers is not None else Timers()
        V = du.function_space
        v, w = ufl.TestFunction(V), ufl.TrialFunction(V)
        residual = ufl.inner(operator.sigma, mandel_strain(v)) * operator.dx - external(v)
        jacobian = ufl.derivative(residual, du, w)
        f_form, j_form, self._operators = operator.replace_in(residual, jacobian)
        options = {
            "snes_type": "newtonls",
            # 'bt' has been seen to stop early with a wrong answer on plasticity.
            "snes_linesearch_type": "basic",
            "snes_rtol": rtol,
            "snes_atol": atol * force_scale,
            "snes_stol": 0.0,  # no step-norm convergence: only the residual counts
            "snes_max_it": max_it,
            "snes_divergence_tolerance": 1e8,
            "ksp_type": "preonly",
            "pc_type": "lu",  # the tangent is not symmetric after the peak
        }
        if linear_solver == "mumps":
            options["pc_factor_mat_solver_type"] = "mumps"
        elif linear_solver != "petsc":
            raise ValueError(f"linear_solver = {linear_solver!r}: use 'mumps' or 'petsc'")
        self.problem = NonlinearProblem(
            f_form, du, bcs=list(bcs), J=j_form, petsc_options_prefix=prefix, petsc_options=options
        )
        snes = self.problem.solver
        self.bcs = list(bcs)
        snes.setFunction(self._residual, self.problem.b)
        #: Out-of-balance continuation: ``(vector, scale)`` added to the
        #: residual, or None (see :meth:`LoadStepper` re-equilibration).
        self.offset: tuple[PETSc.Vec, float] | None = None
        self._zero = self.problem.x.duplicate()
        self._out_of_balance = self.problem.b.duplicate()
        jacobian_kwargs = {
            "u": self.problem.u,
            "jacobian": self.problem.J,
            "preconditioner": self.problem.preconditioner,
            "bcs": list(bcs),
        }
        snes.setJacobian(
            self._timed(assemble_jacobian, "assembly"),
            self.problem.A,
            self.problem.P_mat,
            kargs=jacobian_kwargs,
        )
        self._norms: list[float] = []
        snes.setMonitor(lambda _snes, _it, norm: self._norms.append(float(norm)))

    def _timed(self, fn, name):
        def wrapped(*args, **kwargs):
            t0 = time.perf_counter()
            out = fn(*args, **kwargs)
            self.timers.add(name, time.perf_counter() - t0)
            return out

        return wrapped

    def _residual(self, snes, x, b) -> None:
        """Residual at ``x`` with the material updated first (cf.
        ``dolfinx_external_operator.petsc.assemble_residual_with_callback``),
        plus the optional scaled out-of-balance vector."""
        x.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
        x.copy(self.du.x.petsc_vec)
        self.du.x.scatter_forward()
        self._timed_update()
        t0 = time.perf_counter()
        with b.localForm() as b_local:
            b_local.set(0.0)
        assemble_vector(b, self.problem.F)
        apply_lifting(b, [self.problem.J], [self.bcs], [x], -1.0)
        b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        if self.offset is not None and self.offset[1] != 0.0:
            b.axpy(self.offset[1], self.offset[0])
        set_bc(b, self.bcs, x, -1.0)
        self.timers.add("assembly", time.perf_counter() - t0)

    def out_of_balance(self) -> PETSc.Vec:
        """The residual of the committed state (``du = 0``, current loads).

        Returns one work vector, overwritten at each call (a vector per call
        would be freed by the garbage collector at moments that differ between
        ranks, and destroying a parallel PETSc object is collective).
        """
        saved, self.offset = self.offset, None
        r = self._out_of_balance
        self._zero.set(0.0)
        self._residual(None, self._zero, r)
        self.offset = saved
        self.du.x.array[:] = 0.0
        return r

    def _timed_update(self):
        t0 = time.perf_counter()
        self.operator.evaluate(self._operators)
        self.timers.add("constitutive", time.perf_counter() - t0)

    def solve(self) -> SolveResult:
        """Solve for ``du`` from its current value; check the converged reasons."""
        self._norms = []
        t0 = time.perf_counter()
        c0 = self.timers.get("constitutive", 0.0) + self.timers.get("assembly", 0.0)
        self.problem.solve()
        snes = self.problem.solver
        reason = snes.getConvergedReason()
        its = snes.getIterationNumber()
        ksp_reason = snes.getKSP().getConvergedReason()
        elapsed = time.perf_counter() - t0
        spent = self.timers.get("constitutive", 0.0) + self.timers.get("assembly", 0.0) - c0
        self.timers.add("linear solve and other", elapsed - spent)
        ok = reason in ACCEPTED_REASONS and (ksp_reason > 0 or its == 0)
        ok = ok and bool(np.isfinite(self.du.x.array).all())
        return SolveResult(ok, its, reason, ksp_reason, list(self._norms))


@dataclasses.dataclass
class StepInfo:
    """What one committed load step did."""

    index: int
    t: float
    dt: float
    iterations: int
    event_rounds: int
    events: int
    attempts: int
    residual_norms: list[float]
    wall: float
    reequilibration_cuts: int = 0


class LoadStepper:
    """Adaptive load stepping with cut-back, growth and the material event loop.

    Args:
        solver: The step solver.
        u: Committed total displacement (``u += du`` after each solve).
        set_load: ``set_load(t_start, t_end)`` sets the Dirichlet increments of
            ``du`` for the step from ``t_start`` to ``t_end`` and the loads at
            ``t_end``; called with ``t_start == t_end`` for re-equilibration.
        dt: First increment of the load parameter.
        dt_min: Smallest increment; below it the run stops with StepFailure.
        dt_max: Largest increment.
        grow: Factor applied after an easy step (<= easy_iterations Newton its).
        cut: Factor applied after a failure.
        easy_iterations: Newton iterations that count as easy.
        max_event_rounds: Bound of the event loop of one step.
        log: Callable receiving progress messages (e.g. print on rank 0).
        predictor: Start Newton from the previous increment, scaled to ``dt``.
    """

    def __init__(
        self,
        solver: StepSolver,
        u: fem.Function,
        set_load: Callable[[float, float], None],
        dt: float,
        dt_min: float,
        dt_max: float | None = None,
        grow: float = 1.5,
        cut: float = 0.5,
        easy_iterations: int = 4,
        max_event_rounds: int = 50,
        log: Callable[[str], None] | None = None,
        predictor: bool = True,
    ):
        if not (dt > 0 and dt_min > 0 and dt_min <= dt):
            raise ValueError(f"need 0 < dt_min <= dt, got dt = {dt}, dt_min = {dt_min}")
        self.solver = solver
        self.operator = solver.operator
        self.u = u
        self.set_load = set_load
        self.dt = dt
        self.dt_min = dt_min
        self.dt_max = dt_max if dt_max is not None else dt
        self.grow = grow
        self.cut = cut
        self.easy_iterations = easy_iterations
        self.max_event_rounds = max_event_rounds
        self.log = log or (lambda msg: None)
        self.timers = solver.timers
        self.n_failures = 0
        #: Start each load step from the previous step's increment (scaled).
        self.predictor = predictor
        self._previous = None
        self._converged_du = None
        #: The committed steps of the last :meth:`run`.
        self.history: list[StepInfo] = []
        #: Halvings allowed in the re-equilibration after events (as the drivers' max_cuts).
        self.max_reequilibration_cuts = 12

    # -- committed-state snapshot --------------------------------------------
    def _snapshot(self):
        return self.u.x.array.copy(), self.operator.state0.copy()

    def _restore(self, snap) -> None:
        u_saved, state_saved = snap
        self.u.x.array[:] = u_saved
        self.u.x.scatter_forward()
        self.solver.du.x.array[:] = 0.0
        self.operator.set_state(state_saved)

    def _solve_and_commit(self, guess: np.ndarray | None = None) -> tuple[bool, object]:
        du = self.solver.du
        du.x.array[:] = 0.0 if guess is None else guess
        result = self.solver.solve()
        if result.converged:
            self._converged_du = du.x.array.copy()
            self.u.x.array[:] += du.x.array
            self.u.x.scatter_forward()
            self.operator.advance()
        du.x.array[:] = 0.0
        return result.converged, result

    def try_step(self, t: float, dt: float) -> tuple[bool, dict]:
        """One atomic attempt: load increment, then the event loop."""
        snap = self._snapshot()
        self.set_load(t, t + dt)
        # Predictor: the previous load step's increment, scaled. The drained
        # response of the 3D-H law with a frozen buckled set is piecewise
        # smooth and its equilibrium need not be unique; starting every step
        # the same way (as the material-point drivers do) follows the branch
        # continued from the previous step.
        guess = None
        if self.predictor and self._previous is not None:
            guess = self._previous[0] * (dt / self._previous[1])
        ok, result = self._solve_and_commit(guess)
        main_du = self._converged_du if ok else None
        info = {"iterations": result.iterations, "norms": result.residual_norms, "rounds": 0,
                "events": 0, "cuts": 0, "why": "" if ok else result.describe()}
        if ok:
            t_ev = time.perf_counter()
            ok = self._event_loop(t + dt, info)
            self.timers.add("event loop", time.perf_counter() - t_ev)
        if not ok:
            self._restore(snap)
        elif main_du is not None:
            self._previous = (main_du, dt)
        return ok, info

    def _event_loop(self, t: float, info: dict) -> bool:
        """Commit pending events and re-equilibrate at the load ``t``, until none are left."""
        while (pending := self.operator.pending_events()) > 0:
            if info["rounds"] >= self.max_event_rounds:
                info["why"] = (f"event loop did not settle in {self.max_event_rounds} rounds "
                               f"({pending} events still pending)")
                return False
            info["events"] += self.operator.commit_events()
            info["rounds"] += 1
            self.set_load(t, t)
            ok, why = self._reequilibrate(info)
            if not ok:
                info["why"] = f"re-equilibration after events: {why}"
                return False
        return True

    def _reequilibrate(self, info: dict) -> tuple[bool, str]:
        """Restore equilibrium at fixed loads after events, by continuation.

        Buckling can make the stress jump so far that no Newton iterate reaches
        equilibrium at once (in a drained test the lateral stress may jump
        across the confining pressure). The out-of-balance force ``r_c`` of
        the committed state is then removed in committed fractions: solve
        ``F(du) + (1 - f / remaining) r_c = 0``, first with ``f = remaining``,
        halving ``f`` on failure and doubling it again after a success, exactly
        as the material-point drivers do with their stress targets. The
        continuation stops early (successfully) as soon as new events are
        pending, so the caller commits them first.
        """
        remaining, size, cuts = 1.0, 1.0, 0
        try:
            while remaining > 0.0:
                f = min(size, remaining)
                scale = 1.0 - f / remaining
                self.solver.offset = (self.solver.out_of_balance(), scale) if scale else None
                ok, result = self._solve_and_commit()
                if not ok:
                    cuts += 1
                    info["cuts"] += 1
                    if cuts > self.max_reequilibration_cuts:
                        norms = ", ".join(f"{r:.2e}" for r in result.residual_norms)
                        return False, (f"{result.describe()} with {f:.3g} of the out-of-balance "
                                       f"force after {cuts - 1} cuts; residual norms {norms}")
                    size = f * 0.5
                    continue
                remaining -= f
                if remaining > 0.0 and self.operator.pending_events() > 0:
                    return True, ""
                size = min(1.0, 2.0 * size)
        finally:
            self.solver.offset = None
        return True, ""

    def run(self, t0: float, t1: float, on_step: Callable[[StepInfo], None] | None = None):
        """Advance the load parameter from ``t0`` to ``t1``.

        Returns:
            The list of :class:`StepInfo` of the committed steps.

        Raises:
            StepFailure: The increment fell below ``dt_min``; the committed
                state is the last converged one.
        """
        t, steps = t0, []
        self.history = steps
        dt = self.dt
        span = t1 - t0
        while t < t1 - 1e-12 * abs(span):
            dt = min(dt, self.dt_max, t1 - t)
            attempts = 0
            wall0 = time.perf_counter()
            while True:
                attempts += 1
                ok, info = self.try_step(t, dt)
                if ok:
                    break
                self.n_failures += 1
                new_dt = dt * self.cut
                self.log(f"  step from t = {t:.6g} with dt = {dt:.3g} failed ({info['why']}); "
                         f"retrying with dt = {new_dt:.3g}")
                if new_dt < self.dt_min * (1 - 1e-12):
                    raise StepFailure(
                        f"load step from t = {t:.6g} failed with the minimum increment "
                        f"dt = {dt:.3g} (dt_min = {self.dt_min:.3g}): {info['why']}"
                    )
                dt = new_dt
            t += dt
            step = StepInfo(len(steps) + 1, t, dt, info["iterations"], info["rounds"],
                            info["events"], attempts, info["norms"], time.perf_counter() - wall0,
                            info["cuts"])
            steps.append(step)
            if on_step is not None:
                on_step(step)
            if info["iterations"] <= self.easy_iterations and attempts == 1:
                dt *= self.grow
        return steps
