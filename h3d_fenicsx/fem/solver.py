"""Newton (PETSc SNES) solution of a load step and adaptive load stepping.

:class:`StepSolver` wraps DOLFINx 0.11's SNES-based
:class:`dolfinx.fem.petsc.NonlinearProblem` around the residual of a
:class:`~h3d_fenicsx.fem.operator.MaterialOperator`, with the material update
called before every residual assembly. ``NonlinearProblem.solve`` neither
raises on divergence nor restores ``du``: :meth:`StepSolver.solve` therefore
checks the SNES and KSP converged reasons itself and accepts only
residual-norm convergence (step-norm convergence is switched off).

:class:`LoadStepper` drives a load parameter from ``t0`` to ``t1`` with the
package's one step controller (:mod:`h3d_fenicsx.stepping`: cut-back, growth,
the event loop and re-equilibration by continuation, shared with the
material-point drivers); :class:`SpecimenStep` is what one solve of the
specimen is to it: a step is atomic, and on failure the displacement, the
material state and the stress coefficient are restored to the last converged
state.
"""

from __future__ import annotations

import atexit
import dataclasses
import math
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
from mpi4py import MPI
from petsc4py import PETSc

from h3d_fenicsx.fem.operator import MaterialOperator, mandel_strain
from h3d_fenicsx.stepping import Attempt, StepController, StepFailure, StepInfo, StopNow, Timers

__all__ = [
    "LoadStepper",
    "SpecimenStep",
    "StepFailure",
    "StepInfo",
    "StepSolver",
    "StopNow",
    "Timers",
]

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


def _forget_unread_options(names: Sequence[str]) -> None:
    """Remove the options of ``names`` that nothing has read (at exit, before PETSc's
    finalisation lists them as possible spelling mistakes)."""
    opts = PETSc.Options()
    for name in names:
        if not opts.used(name):
            opts.delValue(name)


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


class StepSolver:
    """SNES solver of the equilibrium of one load step.

    An iterate that the last residual norms predict to be the converged one is
    evaluated without the tangent (:meth:`_expect_convergence`): the result does not
    change, the last update of most solves is cheaper.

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
        linear_solver: ``"mumps"`` (default): direct LU; on several ranks every rank
            gathers the matrix and factorises it with sequential MUMPS (PETSc's
            ``redundant`` PC), which gives the same numbers at every factorisation.
            ``"mumps-distributed"``: distributed MUMPS, for large meshes; it is not
            repeatable bit for bit (it assembles the ranks' contributions in the order
            their messages arrive: on 2 ranks, one matrix of 2145 unknowns refactorised
            12 times with one analysis gave 5 different solutions, redundant 1), so two
            runs, or a run and its continuation from a checkpoint, can drift apart by
            rounding. ``"petsc"``: PETSc's LU (serial only).
        internal: ``internal(test)`` returns the UFL internal virtual work; default
            ``int sigma : eps(test) dx`` (a mixed formulation, e.g.
            :mod:`h3d_fenicsx.fem.second_gradient`, supplies its own).
        options_extra: More PETSc options (without the prefix), e.g. MUMPS workspace.
    """

    #: An iterate is evaluated without the tangent when the quadratic estimate of its
    #: residual norm is below this fraction of the tolerance.
    CONVERGENCE_MARGIN = 0.1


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
        internal: Callable | None = None,
        options_extra: dict | None = None,
    ):
        if not force_scale > 0:
            raise ValueError(f"force_scale = {force_scale} must be > 0")
        self.operator = operator
        self.du = du
        self.timers = timers if timers is not None else Timers()
        V = du.function_space
        v, w = ufl.TestFunction(V), ufl.TrialFunction(V)
        if internal is None:
            def internal(test):
                return ufl.inner(operator.sigma, mandel_strain(test)) * operator.dx
        residual = internal(v) - external(v)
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
        if linear_solver not in ("mumps", "mumps-distributed", "petsc"):
            raise ValueError(f"linear_solver = {linear_solver!r}: use 'mumps', "
                             "'mumps-distributed' or 'petsc'")
        #: Every rank factorises the whole matrix (see ``linear_solver``).
        self.redundant = (linear_solver == "mumps"
                          and du.function_space.mesh.comm.size > 1)
        if linear_solver != "petsc":
            options["pc_factor_mat_solver_type"] = "mumps"
        extra = dict(options_extra or {})
        if self.redundant:
            options.update(pc_type="redundant", redundant_ksp_type="preonly",
                           redundant_pc_type="lu",
                           redundant_pc_factor_mat_solver_type="mumps")
            del options["pc_factor_mat_solver_type"]
            extra = {("redundant_" + k if k.startswith("mat_mumps_") else k): v
                     for k, v in extra.items()}
        options.update(extra)
        if self.redundant:
            # The inner solver reads its options only when it is first set up; a solver
            # that never solves (a state already in equilibrium) would leave them unread,
            # and PETSc would warn about them at exit.
            atexit.register(_forget_unread_options,
                            [prefix + k for k in options if k.startswith("redundant_")])
        self.problem = NonlinearProblem(
            f_form, du, bcs=list(bcs), J=j_form, petsc_options_prefix=prefix, petsc_options=options
        )
        snes = self.problem.solver
        self.bcs = list(bcs)
        snes.setFunction(self._residual, self.problem.b)
        #: Out-of-balance continuation: ``(vector, scale)`` added to the
        #: residual, or None (see :meth:`SpecimenStep.solve_rest`).
        self.offset: tuple[PETSc.Vec, float] | None = None
        self._zero = self.problem.x.duplicate()
        self._out_of_balance = self.problem.b.duplicate()
        self._prediction = self.problem.x.duplicate()
        #: A Jacobian was factorised since :meth:`forget_factorisations`.
        self._factorised = False
        #: The tangent coefficient is that of the last evaluation.
        self._tangent_is_current = True
        self._jacobian_kwargs = {
            "u": self.problem.u,
            "jacobian": self.problem.J,
            "preconditioner": self.problem.preconditioner,
            "bcs": list(bcs),
        }
        snes.setJacobian(self._jacobian, self.problem.A, self.problem.P_mat)
        self._norms: list[float] = []
        snes.setMonitor(lambda _snes, _it, norm: self._norms.append(float(norm)))
        #: Called before every residual evaluation of a solve (every process passes
        #: there in lock-step); raises :class:`~h3d_fenicsx.stepping.StopNow` to stop.
        #: None: no polls.
        self.poll: Callable[[], None] | None = None
        self._stop: StopNow | None = None

    def _jacobian(self, snes, x, J, P) -> None:
        """Assemble the Jacobian (SNES factorises it next, for its linear solve)."""
        if not self._tangent_is_current:
            # The iterate was expected to converge and its update skipped the tangent:
            # update again with it, and assemble the residual again from the same
            # update, so that the Newton step is the one a full update would give.
            self.operator.counters.add("tangent re-evaluations")
            self._timed_update(with_tangent=True)
            self._assemble_residual(x, self.problem.b)
        t0 = time.perf_counter()
        assemble_jacobian(snes, x, J, P, **self._jacobian_kwargs)
        self.timers.add("assembly", time.perf_counter() - t0)
        self.operator.counters.add("jacobians")
        self._factorised = True

    def _residual(self, snes, x, b) -> None:
        """Residual at ``x`` with the material updated first (cf.
        ``dolfinx_external_operator.petsc.assemble_residual_with_callback``),
        plus the optional scaled out-of-balance vector."""
        if self._stop_requested():
            # An exception cannot leave a PETSc callback cleanly: a NaN residual ends
            # the SNES solve at once (on every process), and :meth:`_solve` raises.
            b.set(math.nan)
            return
        x.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
        x.copy(self.du.x.petsc_vec)
        self.du.x.scatter_forward()
        self._timed_update(with_tangent=snes is None or not self._expect_convergence(snes))
        self._assemble_residual(x, b)

    def _stop_requested(self) -> bool:
        """Poll for a stop (collective); remember the :class:`StopNow` for :meth:`_solve`."""
        if self._stop is None and self.poll is not None:
            try:
                self.poll()
            except StopNow as stop:
                self._stop = stop
        return self._stop is not None

    def _expect_convergence(self, snes) -> bool:
        """Whether the iterate about to be evaluated is expected to end the solve.

        Its tangent is then not needed (SNES asks for no Jacobian after the last
        iterate), and skipping it saves a good part of a constitutive update. Newton
        converging quadratically, ``r_{k+1} = C r_k^2`` with ``C = r_k / r_{k-1}^2``
        from the last two residual norms; the iterate is expected to converge if that
        estimate is below :attr:`CONVERGENCE_MARGIN` times the tolerance. A wrong guess
        costs one more update (:meth:`_jacobian`), never a different result.
        """
        norms = self._norms
        if len(norms) < 2 or not 0.0 < norms[-1] < norms[-2]:
            return False
        rtol, atol = snes.getTolerances()[:2]
        tolerance = max(atol, rtol * norms[0])
        return norms[-1] ** 3 / norms[-2] ** 2 < self.CONVERGENCE_MARGIN * tolerance

    def _assemble_residual(self, x, b) -> None:
        """The residual from the stress and tangent coefficients as they are."""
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

    def committed_residual(self) -> PETSc.Vec:
        """The out-of-balance of the committed state (``du = 0``, current loads).

        The Dirichlet rows hold the prescribed increments of ``du``: zero at the loads
        of a re-equilibration (``set_load(t, t)``).

        Assembled from the stress coefficient, which holds the committed stress between
        solves (set by :meth:`MaterialOperator.advance`, ``commit_events`` and
        ``discard_trial``): no constitutive update is run.

        Returns one work vector, overwritten at each call (a vector per call
        would be freed by the garbage collector at moments that differ between
        ranks, and destroying a parallel PETSc object is collective).
        """
        saved, self.offset = self.offset, None
        r = self._out_of_balance
        self._zero.set(0.0)
        self.du.x.array[:] = 0.0
        self._assemble_residual(self._zero, r)
        self.offset = saved
        return r

    def forget_factorisations(self) -> None:
        """From now on :meth:`predict` uses only Jacobians factorised after this call."""
        self._factorised = False

    def predict(self, rhs: PETSc.Vec, factor: float = 1.0) -> np.ndarray | None:
        """``-factor J^{-1} rhs`` with the last factorised Jacobian: one back-substitution.

        The LU factors of the last Newton iteration are still in the linear solver
        (the matrix has not changed since), so this costs no factorisation and no
        constitutive update.

        Returns:
            The local values (ghosts included) of the prediction of ``du``, or None
            if no Jacobian was factorised since :meth:`forget_factorisations` or the
            back-substitution failed (the same answer on every rank).
        """
        if not self._factorised:
            return None
        t0 = time.perf_counter()
        ksp = self.problem.solver.getKSP()
        y = self._prediction
        ksp.solve(rhs, y)
        self.operator.counters.add("predictor solves")
        ok = ksp.getConvergedReason() > 0
        y.scale(-factor)
        y.copy(self.du.x.petsc_vec)
        self.du.x.scatter_forward()
        guess = self.du.x.array.copy()
        self.du.x.array[:] = 0.0
        ok = ok and bool(np.isfinite(guess).all())
        ok = self.du.function_space.mesh.comm.allreduce(ok, op=MPI.LAND)
        self.timers.add("linear solve and other", time.perf_counter() - t0)
        return guess if ok else None

    def _timed_update(self, with_tangent: bool = True):
        t0 = time.perf_counter()
        self.operator.evaluate(self._operators, with_tangent)
        self._tangent_is_current = with_tangent
        self.timers.add("constitutive", time.perf_counter() - t0)

    def solve(self, reference_norm: float | None = None) -> SolveResult:
        """Solve for ``du`` from its current value; check the converged reasons.

        Args:
            reference_norm: The residual norm the relative tolerance refers to; default
                that of the first iterate (SNES's own rule). A solve started from a
                prediction passes the norm at ``du = 0``, so that it stops at the same
                residual as a solve started from zero would (a good start must not make
                the tolerance tighter, and so cost iterations).
        """
        start = self.du.x.array.copy()
        options = PETSc.Options(self.problem.solver.getKSP().getOptionsPrefix() or "")
        name = ("redundant_" if self.redundant else "") + "mat_mumps_icntl_14"
        before = options.getString(name) if options.hasName(name) else None
        grown = False
        try:
            while True:
                result = self._solve(reference_norm)
                if result.converged:
                    return result
                info, workspace = self._failed_mumps_factorisation(options, name)
                if info:
                    # MUMPS cannot refactorise after a failed factorisation (INFOG(1) = -3
                    # at the next solve, seen): the next solve starts from a new factor.
                    self.problem.solver.getKSP().getPC().reset()
                    self._factorised = False
                if (info not in self.MUMPS_WORKSPACE_ERRORS
                        or workspace >= self.MUMPS_MAX_WORKSPACE):
                    return result
                # The new factor reads ICNTL(14) from the options (setting it on the
                # failed factor does not help, measured); only while this solve lasts.
                options[name] = min(4 * max(workspace, 25), self.MUMPS_MAX_WORKSPACE)
                grown = True
                self.operator.counters.add("MUMPS workspace increases")
                self.du.x.array[:] = start  # the same solve again, with more workspace
        finally:
            if grown:
                if before is None:
                    options.delValue(name)
                else:
                    options[name] = before

    #: MUMPS' errors for want of workspace (INFOG(1)): -8 (integer), -9 (real). Saddle
    #: points with a small modulus on one block (the second gradient's ``D`` on coarse
    #: cells) delay many pivots, past the workspace MUMPS estimated (seen: the footing
    #: with D = 3.5 N, INFOG(1) = -9 with ICNTL(14) = 200, solved with 800). :meth:`solve`
    #: then repeats the solve with four times the workspace, up to
    #: :attr:`MUMPS_MAX_WORKSPACE` %; the workspace does not change the arithmetic.
    MUMPS_WORKSPACE_ERRORS = (-8, -9)
    MUMPS_MAX_WORKSPACE = 5000

    def _failed_mumps_factorisation(self, options, name: str) -> tuple[int, int]:
        """``(INFOG(1), ICNTL(14))`` of a MUMPS factor whose factorisation failed, or
        ``(0, 0)`` (none failed, or not MUMPS). INFOG is global: the same on every rank.

        The factor inside the redundant PC is out of petsc4py's reach: a failed
        factorisation there (the KSP's reason) counts as a want of workspace (-9).
        """
        ksp = self.problem.solver.getKSP()
        pc = ksp.getPC()
        if self.redundant:
            if ksp.getConvergedReason() != PETSc.KSP.ConvergedReason.DIVERGED_PCSETUP_FAILED:
                return 0, 0
            return -9, int(options.getInt(name)) if options.hasName(name) else 20
        if pc.getFactorSolverType() != "mumps":
            return 0, 0
        factor = pc.getFactorMatrix()
        info = factor.getMumpsInfog(1)
        return (info, factor.getMumpsIcntl(14)) if info < 0 else (0, 0)

    def _solve(self, reference_norm: float | None) -> SolveResult:
        self._norms = []
        t0 = time.perf_counter()
        c0 = self.timers.get("constitutive", 0.0) + self.timers.get("assembly", 0.0)
        snes = self.problem.solver
        tolerances = snes.getTolerances()
        if reference_norm is not None:
            rtol, atol = tolerances[0], tolerances[1]
            snes.setTolerances(rtol=0.0, atol=max(atol, rtol * reference_norm))
        try:
            self.problem.solve()
        finally:
            if reference_norm is not None:
                snes.setTolerances(*tolerances)
        if self._stop is not None:
            stop, self._stop = self._stop, None
            raise stop
        # ksp "preonly" with LU: one back-substitution per Newton iteration
        self.operator.counters.add("linear solves", snes.getIterationNumber())
        reason = snes.getConvergedReason()
        its = snes.getIterationNumber()
        ksp_reason = snes.getKSP().getConvergedReason()
        elapsed = time.perf_counter() - t0
        spent = self.timers.get("constitutive", 0.0) + self.timers.get("assembly", 0.0) - c0
        self.timers.add("linear solve and other", elapsed - spent)
        ok = reason in ACCEPTED_REASONS and (ksp_reason > 0 or its == 0)
        ok = ok and bool(np.isfinite(self.du.x.array).all())
        ok = self.du.function_space.mesh.comm.allreduce(ok, op=MPI.LAND)  # one verdict
        return SolveResult(ok, its, reason, ksp_reason, list(self._norms))


class SpecimenStep:
    """The FE solve of a load step as a :class:`~h3d_fenicsx.stepping.SteppedProblem`.

    Args:
        solver: The step solver.
        u: Committed total displacement (``u += du`` after each converged solve).
        set_load: ``set_load(t_start, t_end)`` sets the Dirichlet increments of ``du``
            for the step from ``t_start`` to ``t_end`` and the loads at ``t_end``; called
            with ``t_start == t_end`` for re-equilibration.
        predictor: Start Newton from the previous step's increment, scaled to ``dt``.
            The drained response of the 3D-H law with a frozen buckled set is piecewise
            smooth and its equilibrium need not be unique; starting every step the same
            way (as the material-point drivers do) follows the branch continued from the
            previous step.
        rest_predictor: Start each re-equilibration from the prediction of the last
            factorised Jacobian of the step (:meth:`StepSolver.predict`) instead of
            zero, with the tolerance of a start from zero; if that solve fails, it is
            repeated from zero before the controller cuts the fraction (the rule of
            :meth:`solve_rest`, shared with the material-point drivers).
    """

    def __init__(self, solver: StepSolver, u: fem.Function,
                 set_load: Callable[[float, float], None], predictor: bool = True,
                 rest_predictor: bool = True):
        self.solver = solver
        self.operator = solver.operator
        self.u = u
        self.set_load = set_load
        self.predictor = predictor
        self.rest_predictor = rest_predictor
        self._t_end = 0.0
        #: The Newton predictor: (du of the last committed load increment, its dt) or None.
        self.previous = None
        self._candidate = None

    def snapshot(self):
        # The material state is protected in place (no copy); u is small.
        self.operator.protect_committed()
        self.operator.counters.add("state bytes copied", self.u.x.array.nbytes)
        return self.u.x.array.copy()

    def restore(self, snap) -> None:
        self.u.x.array[:] = snap
        self.u.x.scatter_forward()
        self.solver.du.x.array[:] = 0.0
        self.operator.restore_committed()

    def _solve_and_commit(self, guess=None, reference_norm=None
                          ) -> tuple[Attempt, np.ndarray | None]:
        """Solve for ``du`` from ``guess``; if converged, ``u += du`` and commit the state.

        Returns the attempt and (if converged) a copy of the converged ``du``.
        """
        du = self.solver.du
        du.x.array[:] = 0.0 if guess is None else guess
        result = self.solver.solve(reference_norm)
        converged_du = None
        if result.converged:
            converged_du = du.x.array.copy()
            self.u.x.array[:] += du.x.array
            self.u.x.scatter_forward()
            self.operator.advance()
        else:
            self.operator.discard_trial()
        du.x.array[:] = 0.0
        why = "" if result.converged else result.describe()
        return Attempt(result.converged, result.iterations, 0, why,
                       result.residual_norms), converged_du

    def solve_increment(self, t: float, dt: float) -> Attempt:
        self.set_load(t, t + dt)
        self._t_end = t + dt
        # Re-equilibrations predict with this step's factorisations only: a run
        # continued from a checkpoint (which keeps no factorisation) does the same.
        self.solver.forget_factorisations()
        guess = None
        if self.predictor and self.previous is not None:
            guess = self.previous[0] * (dt / self.previous[1])
        attempt, du = self._solve_and_commit(guess)
        self._candidate = None if du is None else (du, dt)
        return attempt

    def solve_rest(self, fraction: float) -> Attempt:
        """Solve ``F(du) = (1 - fraction) r_c`` at the current loads, where ``r_c`` is
        the out-of-balance force of the committed state.

        With ``rest_predictor``, Newton starts from ``-J^{-1} fraction r_c`` (``J`` the
        last factorised Jacobian of the step) and stops at the residual a start from
        zero would stop at; if that fails, from zero.
        """
        self.set_load(self._t_end, self._t_end)
        r_c = self.solver.committed_residual()
        scale = 1.0 - fraction
        self.solver.offset = (r_c, -scale) if scale else None
        try:
            # fraction * r_c is the residual at du = 0, the offset included
            guess = self.solver.predict(r_c, fraction) if self.rest_predictor else None
            reference = fraction * r_c.norm()
            attempt = None
            if guess is not None:
                attempt, _ = self._solve_and_commit(guess, reference)
                if not attempt.converged:
                    self.operator.counters.add("predictor fallbacks")
            if attempt is None or not attempt.converged:
                first = attempt
                attempt, _ = self._solve_and_commit()
                if first is not None:
                    attempt.iterations += first.iterations
        finally:
            self.solver.offset = None
        if not attempt.converged:
            attempt.why += "; residual norms " + ", ".join(
                f"{r:.2e}" for r in attempt.residual_norms)
        return attempt

    def pending_events(self) -> int:
        return self.operator.pending_events()

    def commit_events(self) -> int:
        return self.operator.commit_events()

    def commit_renewal(self) -> int:
        return self.operator.commit_renewal()

    def step_done(self, t: float, dt: float) -> None:
        self.operator.release_committed()
        if self._candidate is not None:
            self.previous = self._candidate


class LoadStepper(StepController):
    """The FE load stepping: :class:`~h3d_fenicsx.stepping.StepController` on the specimen.

    Args:
        solver: The step solver.
        u: Committed total displacement.
        set_load: See :class:`SpecimenStep`.
        dt, dt_min, dt_max, grow, cut, easy_iterations, max_event_rounds, log: See
            :class:`~h3d_fenicsx.stepping.StepController`.
        predictor, rest_predictor: See :class:`SpecimenStep`.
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
        rest_predictor: bool = True,
    ):
        super().__init__(SpecimenStep(solver, u, set_load, predictor, rest_predictor),
                         dt, dt_min, dt_max,
                         grow=grow, cut=cut, easy_iterations=easy_iterations,
                         max_event_rounds=max_event_rounds, log=log, timers=solver.timers,
                         counters=solver.operator.counters)

    def set_poll(self, poll: Callable[[], None] | None) -> None:
        """Poll for a stop at every event round and every residual evaluation: ``poll``
        raises :class:`~h3d_fenicsx.stepping.StopNow` (on every process at once), the
        current step is abandoned and the last committed one restored."""
        self.poll = poll
        self.problem.solver.poll = poll
