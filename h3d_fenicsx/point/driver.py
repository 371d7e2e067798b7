"""The material-point driver: one point of any :class:`Material` through a sequence of steps.

The core of the material-point layer: the step controls (:class:`StepControl`), the
driver (:class:`PointDriver`), its options (:class:`DriverOptions`) and its per-step
record (:class:`PointResults`). The step controls of the triaxial tests are in
:mod:`h3d_fenicsx.point.controls`, the laboratory tests built on them in
:mod:`h3d_fenicsx.point.laboratory`, staged programmes in :mod:`h3d_fenicsx.point.paths`,
the ``h3d-point`` command line in :mod:`h3d_fenicsx.point.cli`. Only the batched
interface of :mod:`h3d_fenicsx.law.material` is used. The driver is the reference the
finite element solve is compared with, step for step, so it follows the FE bookkeeping
exactly:

* the total strain is the running sum of the committed step increments (never
  recomputed as ``i * d_eps``);
* a step is solved by Newton on the unknown (stress-controlled) strain
  components with the material tangent, and a state is committed only after the
  controlled stresses are met (``tol`` relative, default 1e-8, i.e. well inside
  the 1e-6 the tests ask for); a step that fails (no convergence, non-finite
  stress, singular tangent) is cut in halves and retried from the committed
  state, down to a minimum fraction, after which :class:`ConvergenceError` is
  raised -- a non-converged state is never committed;
* laws with discontinuous events (buckling of meso-structures in the 3D-H law,
  see the module docstring of :mod:`h3d_fenicsx.law.material`) are driven by the
  event loop of the kernel issue: solve with the event set frozen -> commit ->
  ``pending_events`` -> ``commit_events`` on the committed state ->
  re-equilibrate at the same strain of the strain-controlled components (zero
  increment there, the stress-controlled ones free) -> repeat (bounded) -> next
  increment.

Conventions. The material side is tension positive, Mandel order
``(xx, yy, zz, sqrt2 yz, sqrt2 xz, sqrt2 xy)``. Everything the driver *reports*
or takes as soil-mechanics input follows the laboratory convention: compression
positive, tensor (not Mandel, not engineering) shear components, the axial
strain ``eps_a`` counted from the start of the test (for the triaxial tests:
from the start of axial loading), ``q = sigma_a - sigma_r`` and
``p = (sigma_a + 2 sigma_r)/3`` with ``sigma_r`` the mean of the two lateral
stresses (paper section 4, eq. 21 for the link of q/p with a friction angle).
Stresses are in Pa.
"""

from __future__ import annotations

import csv
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from h3d_fenicsx.cli import check_count, check_positive
from h3d_fenicsx.law.material import Material
from h3d_fenicsx.stepping import Attempt, StepController, StepFailure, StepInfo

__all__ = [
    "AXES",
    "COMPONENTS",
    "ConvergenceError",
    "DriverError",
    "DriverOptions",
    "PointDriver",
    "PointResults",
    "StepControl",
    "component_control",
    "plot_results",
    "read_csv",
]


#: Loading axis name -> index of the axial normal component.
AXES = {"x1": 0, "x2": 1, "x3": 2}
#: Names of the six components, in Mandel order.
COMPONENTS = ("xx", "yy", "zz", "yz", "xz", "xy")
#: Mandel index of the shear component between axes i and j.
_SHEAR_INDEX = {(1, 2): 3, (0, 2): 4, (0, 1): 5}
_SQRT2 = math.sqrt(2.0)
#: Soil-tensor components (compression positive) from material Mandel components.
_TO_SOIL = -np.array([1.0, 1.0, 1.0, 1.0 / _SQRT2, 1.0 / _SQRT2, 1.0 / _SQRT2])


class DriverError(RuntimeError):
    """A material-point run could not be completed (bad input or failure)."""


class ConvergenceError(DriverError):
    """A step could not be converged even with the smallest allowed increment."""


# --------------------------------------------------------------------------------------
# Step controls (material convention)
# --------------------------------------------------------------------------------------


@dataclass
class StepControl:
    """One load step, in the material's convention (tension positive, Mandel).

    The strain increment of the step is ``deps = fixed + free @ u`` where ``u``
    (``k`` unknowns) is found by Newton so that ``rows @ stress = target`` at
    the end of the step. Per-component mixed control is the special case where
    ``free`` holds the unit columns of the stress-controlled components and
    ``rows`` the matching unit rows; the undrained test uses the combination
    ``eps_2 - eps_3`` as unknown and ``sigma_2 - sigma_3 = 0`` as condition.

    Attributes:
        fixed: Prescribed part of the strain increment, shape (6,).
        free: Directions of the unknown strain increments, shape (6, k).
        rows: Controlled stress combinations, shape (k, 6).
        target: Their values at the end of the step, shape (k,).
        key: Name of the control.
        predict: Start Newton from the converged unknowns of the previous step
            with the same key (scaled to the step); re-equilibration steps after
            events start from zero instead.
    """

    fixed: np.ndarray
    free: np.ndarray
    rows: np.ndarray
    target: np.ndarray
    key: str = "step"
    predict: bool = True

    def __post_init__(self):
        self.fixed = np.asarray(self.fixed, dtype=np.float64).reshape(6)
        self.free = np.asarray(self.free, dtype=np.float64).reshape(6, -1)
        k = self.free.shape[1]
        self.rows = np.asarray(self.rows, dtype=np.float64).reshape(k, 6)
        self.target = np.asarray(self.target, dtype=np.float64).reshape(k)
        for name in ("fixed", "free", "rows", "target"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise DriverError(f"step control '{self.key}': {name} is not finite")

    @property
    def n_unknowns(self) -> int:
        return self.free.shape[1]

    def at_rest(self) -> StepControl:
        """The re-equilibration step: same stress targets, zero prescribed strain."""
        return StepControl(np.zeros(6), self.free, self.rows, self.target, self.key + ":rest",
                           predict=False)


def component_control(strain_increment, stress_target, key="mixed") -> StepControl:
    """Per-component mixed control in the material convention.

    Args:
        strain_increment: Six values (Mandel, tension positive); ``None`` or NaN
            marks a stress-controlled component.
        stress_target: Six values (Mandel, tension positive); used only where the
            strain is not prescribed.
        key: Name of the control.
    """
    strain_increment = [np.nan if v is None else float(v) for v in strain_increment]
    fixed = np.nan_to_num(np.array(strain_increment), nan=0.0)
    stress_ctrl = [i for i in range(6) if math.isnan(strain_increment[i])]
    eye = np.eye(6)
    target = np.array([float(stress_target[i]) for i in stress_ctrl])
    return StepControl(fixed, eye[:, stress_ctrl], eye[stress_ctrl, :], target, key)


# --------------------------------------------------------------------------------------
# Options, per-step information and results
# --------------------------------------------------------------------------------------


@dataclass
class DriverOptions:
    """Numerical options of the drivers.

    Attributes:
        tol: Relative tolerance on the controlled stresses (relative to the
            largest of the targets and the current mean stress).
        max_iter: Newton iterations per attempt before the step is cut.
        max_cuts: A step may be halved this many times (minimum fraction of a
            step 2**-max_cuts) before :class:`ConvergenceError`.
        max_event_rounds: Event-commit/re-equilibrate rounds allowed after one
            committed (sub-)step before :class:`DriverError`.
        shear: ``"stress"`` (default): shear stresses held at zero, shear
            strains free -- the homogeneous solution of a specimen between
            smooth platens, as in the FE; ``"strain"``: shear strains held at
            zero.
        progress_every: Print a progress line to stderr every N steps (None:
            silent).
        n_substeps: If given, set ``material.n_substeps`` before the run (the
            number of kernel sub-steps per step, fixed for the whole step).
        on_step: Called as ``on_step(step, driver)`` after every recorded step
            (step 0 = the starting state), e.g. to keep snapshots of the state.
        axisymmetric: Tie the two lateral strains together (one unknown, their
            mean stress controlled) and hold the shear strains at zero. The fast
            path for orientation sets valid only for loading axisymmetric about
            the axis (``axisym:*`` sets, axis x1); for an isotropic law the answer
            is the same as without it.
        max_strain_increment: A Newton iterate whose strain increment has a
            component larger than this (in absolute value) is rejected and the
            step cut: it guards against "solutions" with absurd strains when the
            material has lost its stiffness in some direction (collapse).
        stop_on_failure: On a step that cannot be completed (minimum increment,
            event loop not settling, e.g. a material point that has lost all its
            meso-structures), stop and return the steps done so far, with the
            reason in ``meta["failed"]``, instead of raising.
        rest_predictor: Start each re-equilibration after events from the prediction
            of the step's last Jacobian (then from zero if that fails), as the FE
            does (:class:`h3d_fenicsx.fem.solver.SpecimenStep`).
    """

    tol: float = 1e-8
    max_iter: int = 25
    max_cuts: int = 12
    max_event_rounds: int = 200
    shear: str = "stress"
    progress_every: int | None = None
    n_substeps: int | None = None
    on_step: Callable[[int, PointDriver], None] | None = None
    axisymmetric: bool = False
    stop_on_failure: bool = False
    max_strain_increment: float = 0.05
    rest_predictor: bool = True

    def __post_init__(self):
        if not (math.isfinite(self.max_strain_increment) and self.max_strain_increment > 0.0):
            raise DriverError(f"max_strain_increment = {self.max_strain_increment!r} is not "
                              "allowed: it must be finite and > 0")
        if not (math.isfinite(self.tol) and 0.0 < self.tol < 1e-2):
            raise DriverError(f"tol = {self.tol!r} is not allowed: it must be in (0, 1e-2)")
        for name in ("max_iter", "max_cuts", "max_event_rounds"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 1):
                raise DriverError(f"{name} = {v!r} is not allowed: it must be an integer >= 1")
        if self.shear not in ("stress", "strain"):
            raise DriverError(f"shear = {self.shear!r} is not allowed: use 'stress' or 'strain'")
        if self.progress_every is not None and not (
            isinstance(self.progress_every, int) and self.progress_every >= 1
        ):
            raise DriverError(f"progress_every = {self.progress_every!r}: must be an integer >= 1")
        if self.n_substeps is not None and not (
            isinstance(self.n_substeps, int) and self.n_substeps >= 1
        ):
            raise DriverError(f"n_substeps = {self.n_substeps!r}: must be an integer >= 1")


@dataclass
class PointResults:
    """Per-step record of a material-point run (entry 0 = the starting state).

    All arrays in the soil convention (compression positive, Pa, tensor shear).

    Attributes:
        test: Name of the test.
        axis: Loading axis (``"x1"``, ``"x2"`` or ``"x3"``).
        eps_a: Axial strain from the start of the test.
        q: Deviatoric stress ``sigma_a - sigma_r``.
        p: Mean stress.
        eps_v: Volumetric strain from the start of the test.
        e: Void ratio (None if the law does not provide one).
        q_over_p: q/p (NaN where p = 0).
        strain: Total strain (sum of committed increments) [n, 6], order xx..xy.
        stress: Stress [n, 6].
        quantities: The material's named quantities, each [n].
        iterations, evaluations, events, event_rounds, cuts: per step (int).
        state: The committed state at the end of the run, shape (1, m).
        initial_state: The state the run started from, shape (1, m).
        end_strain: Total strain at the end, material convention (Mandel,
            tension positive): pass it as ``strain=`` to continue the run.
        meta: Inputs of the run (material description, increments, ...).
        preload: The results of the preloading run (isotropic compression), if any.
        stage: Stage number of each row of a programme (:mod:`h3d_fenicsx.point.paths`).
    """

    test: str
    axis: str
    eps_a: np.ndarray
    q: np.ndarray
    p: np.ndarray
    eps_v: np.ndarray
    e: np.ndarray | None
    q_over_p: np.ndarray
    strain: np.ndarray
    stress: np.ndarray
    quantities: dict[str, np.ndarray]
    iterations: np.ndarray
    evaluations: np.ndarray
    events: np.ndarray
    event_rounds: np.ndarray
    cuts: np.ndarray
    state: np.ndarray
    initial_state: np.ndarray
    end_strain: np.ndarray
    meta: dict = field(default_factory=dict)
    preload: PointResults | None = None
    stage: np.ndarray | None = None

    @property
    def n_steps(self) -> int:
        """Number of steps (rows minus the starting row)."""
        return len(self.eps_a) - 1

    def columns(self) -> dict[str, np.ndarray]:
        """The CSV columns, in order."""
        cols: dict[str, np.ndarray] = {
            "step": np.arange(len(self.eps_a)),
            **({} if self.stage is None else {"stage": self.stage}),
            "eps_a": self.eps_a,
            "q_Pa": self.q,
            "p_Pa": self.p,
            "eps_v": self.eps_v,
            "e": self.e if self.e is not None else np.full(len(self.eps_a), np.nan),
            "q_over_p": self.q_over_p,
        }
        for k, c in enumerate(COMPONENTS):
            cols[f"eps_{c}"] = self.strain[:, k]
        for k, c in enumerate(COMPONENTS):
            cols[f"sig_{c}_Pa"] = self.stress[:, k]
        for name, v in self.quantities.items():
            cols[name] = v
        cols["newton_iterations"] = self.iterations
        cols["evaluations"] = self.evaluations
        cols["events"] = self.events
        cols["event_rounds"] = self.event_rounds
        cols["cuts"] = self.cuts
        return cols

    def to_csv(self, path, every: int = 1) -> Path:
        """Write the record as CSV (full precision, ``%.17g``); return the path.

        Args:
            path: File to write (folders are created).
            every: Write every N-th row only (the last row is always written).
        """
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        cols = self.columns()
        n = len(self.eps_a)
        rows = sorted(set(range(0, n, _check_count("every", every))) | {n - 1})
        with path.open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(list(cols))
            for i in rows:
                w.writerow([_fmt(cols[c][i]) for c in cols])
        return path

    def plot(self, path, title: str | None = None) -> Path:
        """Save a 2x3 panel (q, eps_v, q/p, e against eps_a; q-p; e-log p) as PNG."""
        return plot_results([self], path, title=title)


def _fmt(v) -> str:
    if isinstance(v, int | np.integer):
        return str(int(v))
    return f"{float(v) + 0.0:.17g}"  # + 0.0: no "-0" in the file


def read_csv(path) -> dict[str, np.ndarray]:
    """Read a CSV written by :meth:`PointResults.to_csv` as ``column -> array``."""
    with Path(path).open() as f:
        rows = list(csv.reader(f))
    header, data = rows[0], np.array(rows[1:], dtype=np.float64)
    return {h: data[:, j] for j, h in enumerate(header)}


# --------------------------------------------------------------------------------------
# The driver
# --------------------------------------------------------------------------------------


class PointDriver:
    """Drives one material point through a sequence of steps (see module docstring).

    Each :meth:`step` runs the package's step controller
    (:class:`h3d_fenicsx.stepping.StepController`, shared with the FE solve) over the
    fraction ``t`` in [0, 1] of the step: the driver is the controller's
    :class:`~h3d_fenicsx.stepping.SteppedProblem`, one solve being a Newton iteration
    on the unknown strain components.

    Args:
        material: Any :class:`Material`.
        state: Committed starting state, shape (1, m) or (m,); default the
            material's unloaded state.
        options: :class:`DriverOptions`.
        strain: Total strain of the starting state (material convention), so
            that a run continued from a preload keeps summing increments.
    """

    def __init__(self, material: Material, state=None, options: DriverOptions | None = None,
                 strain=None):
        if not isinstance(material, Material):
            raise DriverError(f"material must be a Material, got {type(material).__name__}")
        self.material = material
        self.options = options or DriverOptions()
        if self.options.n_substeps is not None:
            material.n_substeps = self.options.n_substeps
        m = material.state_size
        if state is None:
            state = material.initial_state(1)
        state = np.ascontiguousarray(np.asarray(state, dtype=np.float64).reshape(1, m)).copy()
        self.state = state
        self.strain = np.zeros(6) if strain is None else np.asarray(strain, float).copy()
        self.stress = np.ascontiguousarray(material.stress_of(self.state), dtype=np.float64)[0]
        # Work arrays, reused by every evaluation (n = 1 point).
        self._deps = np.zeros((1, 6))
        self._sig = np.zeros((1, 6))
        self._tan = np.zeros((1, 6, 6))
        self._st1 = np.zeros((1, m))
        self._predictor: dict[str, np.ndarray] = {}
        #: The last Newton Jacobian of the current step (the re-equilibration predictor).
        self._last_jacobian: np.ndarray | None = None
        self._candidate: tuple[str, np.ndarray] | None = None
        self._control: StepControl | None = None
        self._rest: StepControl | None = None
        min_fraction = 0.5**self.options.max_cuts
        self._controller = StepController(
            self, dt=1.0, dt_min=min_fraction, dt_max=1.0, grow=2.0, cut=0.5,
            easy_iterations=None, max_event_rounds=self.options.max_event_rounds,
            min_rest_fraction=min_fraction)

    # -- one evaluation of the law ------------------------------------------------------
    def _evaluate(self, deps: np.ndarray):
        self._deps[0] = deps
        self.material.update(self._deps, self.state, self._sig, self._tan, self._st1)
        return self._sig[0], self._tan[0]

    def _solve(self, control: StepControl, frac: float, target: np.ndarray, ref: float,
               start: np.ndarray | None = None):
        """Newton with backtracking from the committed state; (ok, u, iters, evals).

        ``start``: the first iterate (default the step predictor, or zero).
        """
        opt = self.options
        k = control.n_unknowns
        fixed = control.fixed * frac
        A, B = control.free, control.rows
        u = np.zeros(k)
        if start is not None:
            u = start.copy()
        elif control.predict and control.key in self._predictor:
            u = self._predictor[control.key] * frac
        evals = 1
        sig, tan = self._evaluate(fixed + A @ u)
        if k == 0:
            ok = bool(np.all(np.isfinite(sig)))
            return ok, u, 0, evals
        if not np.all(np.isfinite(sig)) and np.any(u != 0.0):
            # A bad predictor must not cost a cut: restart from u = 0.
            u = np.zeros(k)
            sig, tan = self._evaluate(fixed)
            evals += 1
        r = B @ sig - target
        norm = np.max(np.abs(r)) if np.all(np.isfinite(r)) else np.inf
        for it in range(opt.max_iter + 1):
            if not np.isfinite(norm):
                return False, u, it, evals
            if np.max(np.abs(fixed + A @ u)) > opt.max_strain_increment:
                return False, u, it, evals  # runaway iterate: no stiffness left somewhere
            if norm <= opt.tol * ref:
                return True, u, it, evals
            if it == opt.max_iter:
                break
            jac = B @ tan @ A
            self._last_jacobian = jac
            try:
                du = np.linalg.solve(jac, -r)
            except np.linalg.LinAlgError:
                return False, u, it, evals
            if not np.all(np.isfinite(du)):
                return False, u, it, evals
            # Backtracking: a piecewise-smooth law (contacts switching between
            # sticking and sliding) can make a full Newton step overshoot.
            lam = 1.0
            for _ in range(6):
                u_try = u + lam * du
                sig, tan = self._evaluate(fixed + A @ u_try)
                evals += 1
                r_try = B @ sig - target
                n_try = np.max(np.abs(r_try)) if np.all(np.isfinite(r_try)) else np.inf
                if n_try < norm:
                    break
                lam *= 0.5
            u, r, norm = u_try, r_try, n_try
        return False, u, opt.max_iter, evals

    def _reference(self, control: StepControl, target: np.ndarray) -> float:
        ref = max(np.max(np.abs(control.target), initial=0.0), np.max(np.abs(target), initial=0.0),
                  abs(float(np.mean(self.stress[:3]))))
        return ref if ref > 0.0 else 1e-300

    def _solve_fraction(self, control: StepControl, frac: float, share: float,
                        start: np.ndarray | None = None) -> Attempt:
        """Solve ``frac`` of ``control``'s prescribed strain while the controlled stresses
        go ``share`` of the way from their committed values to the targets; commit if
        converged (the only place the state changes). ``start``: see :meth:`_solve`."""
        current = control.rows @ self.stress
        target = current + share * (control.target - current)
        ref = self._reference(control, target)
        ok, u, its, evals = self._solve(control, frac, target, ref, start)
        if not ok:
            why = (f"fraction {frac:.3g} of the step, prescribed strain increment "
                   f"{np.array2string(control.fixed * frac, precision=3)}, stress target "
                   f"{np.array2string(target, precision=6)}, tol {self.options.tol:g}, "
                   f"{self.options.max_iter} iterations")
            return Attempt(False, its, evals, why)
        deps = control.fixed * frac + control.free @ u
        self.state[...] = self._st1
        self._stress_from_state()
        self.strain = self.strain + deps
        if control.predict and control.n_unknowns:
            self._candidate = (control.key, u / frac)
        return Attempt(True, its, evals)

    # -- the controller's problem (h3d_fenicsx.stepping.SteppedProblem) -----------------
    def snapshot(self):
        return self.state.copy(), self.stress.copy(), self.strain.copy()

    def restore(self, snap) -> None:
        state, stress, strain = snap
        self.state[...] = state
        self.stress, self.strain = stress.copy(), strain.copy()
        self._candidate = None

    def solve_increment(self, t: float, dt: float) -> Attempt:
        # Re-equilibrations predict with the Jacobians of this step only (as the FE).
        self._last_jacobian = None
        # Stress targets are approached linearly from the committed value.
        return self._solve_fraction(self._control, dt, dt / (1.0 - t))

    def solve_rest(self, fraction: float) -> Attempt:
        """Remove ``fraction`` of the out-of-balance of the committed state.

        The rule of the FE (:meth:`h3d_fenicsx.fem.solver.SpecimenStep.solve_rest`):
        with ``rest_predictor``, Newton starts from the prediction of the last Jacobian
        of the step and, if that fails, again from zero; the tolerance is absolute, the
        same for both starts.
        """
        start = self._rest_start(fraction) if self.options.rest_predictor else None
        if start is None:
            return self._solve_fraction(self._rest, fraction, fraction)
        predicted = self._solve_fraction(self._rest, fraction, fraction, start)
        if predicted.converged:
            return predicted
        attempt = self._solve_fraction(self._rest, fraction, fraction)
        attempt.iterations += predicted.iterations
        attempt.evaluations += predicted.evaluations
        return attempt

    def _rest_start(self, fraction: float) -> np.ndarray | None:
        """``-J^{-1} r`` with ``r`` the residual at zero (known without an evaluation:
        the committed stress) and ``J`` the last Jacobian of the step; None without one."""
        control, jac = self._rest, self._last_jacobian
        if control.n_unknowns == 0 or jac is None or jac.shape[0] != control.n_unknowns:
            return None
        current = control.rows @ self.stress
        residual = fraction * (current - control.target)
        try:
            start = -np.linalg.solve(jac, residual)
        except np.linalg.LinAlgError:
            return None
        return start if np.all(np.isfinite(start)) else None

    def pending_events(self) -> int:
        return int(np.sum(self.material.pending_events(self.state)))

    def commit_events(self) -> int:
        n = int(self.material.commit_events(self.state))
        self._stress_from_state()
        return n

    def commit_renewal(self) -> int:
        n = int(self.material.commit_renewal(self.state))
        if n:
            self._stress_from_state()
        return n

    def _stress_from_state(self) -> None:
        """The stress of the committed state, after it changed."""
        self.stress = np.ascontiguousarray(self.material.stress_of(self.state))[0].copy()

    def step_done(self, t: float, dt: float) -> None:
        if self._candidate is not None:
            key, u = self._candidate
            self._predictor[key] = u
            self._candidate = None

    # -- one step ---------------------------------------------------------------------
    def step(self, control: StepControl) -> list[StepInfo]:
        """Run one step (cut back and grown within it, with the event loop).

        Returns:
            The :class:`~h3d_fenicsx.stepping.StepInfo` of the committed fractions of
            the step.

        Raises:
            ConvergenceError: the smallest fraction of the step failed; the state is the
                one committed before it.
        """
        self._control, self._rest = control, control.at_rest()
        try:
            return self._controller.run(0.0, 1.0)
        except StepFailure as exc:
            buckled = self.quantities().get("buckled_fraction", 0.0)
            lost = ("; the material point carries no stress any more (all its "
                    "load-carrying sub-structures are lost)" if buckled >= 1.0 - 1e-12 else "")
            raise ConvergenceError(
                f"step '{control.key}' did not converge with the smallest increment "
                f"({exc.why}); the state was not committed{lost}") from None

    def quantities(self) -> dict[str, float]:
        return {k: float(np.asarray(v).reshape(-1)[0])
                for k, v in self.material.quantities(self.state).items()}


# --------------------------------------------------------------------------------------
# Recording
# --------------------------------------------------------------------------------------


@dataclass
class _StepCounts:
    """The work of one recorded step, summed over its controller steps."""

    iterations: int = 0
    evaluations: int = 0
    events: int = 0
    event_rounds: int = 0
    cuts: int = 0

    @classmethod
    def of(cls, infos: list[StepInfo]) -> _StepCounts:
        return cls(sum(i.total_iterations for i in infos), sum(i.evaluations for i in infos),
                   sum(i.events for i in infos), sum(i.event_rounds for i in infos),
                   sum(i.cuts for i in infos))


class _Recorder:
    """Collects one row per step in the soil convention."""

    def __init__(self, driver: PointDriver, test: str, axis: str, meta: dict):
        self.driver, self.test, self.axis, self.meta = driver, test, axis, meta
        self.a = AXES[axis]
        self.strain0 = driver.strain * _TO_SOIL
        self.initial_state = driver.state.copy()
        self.rows: list = []
        self.t0 = time.perf_counter()
        self.add([])

    def add(self, infos: list[StepInfo]) -> None:
        """Record the committed state after a step made of the controller steps ``infos``."""
        d = self.driver
        info = _StepCounts.of(infos)
        self.rows.append((d.strain * _TO_SOIL, d.stress * _TO_SOIL, d.quantities(), info))
        every = d.options.progress_every
        n = len(self.rows) - 1
        if d.options.on_step is not None:
            d.options.on_step(n, d)
        if every and n > 0 and n % every == 0:
            eps, sig = self.rows[-1][0], self.rows[-1][1]
            a = self.a
            r = [i for i in range(3) if i != a]
            q = sig[a] - 0.5 * (sig[r[0]] + sig[r[1]])
            print(f"[{self.test}] step {n:6d}  eps_a {eps[a] - self.strain0[a]:+.5f}  "
                  f"q {q / 1e3:10.3f} kPa  p {np.mean(sig[:3]) / 1e3:10.3f} kPa  "
                  f"it {info.iterations:2d}  events {info.events:4d}  cuts {info.cuts}  "
                  f"{time.perf_counter() - self.t0:7.1f} s", file=sys.stderr, flush=True)

    def results(self) -> PointResults:
        strain = np.array([r[0] for r in self.rows])
        stress = np.array([r[1] for r in self.rows])
        a = self.a
        lat = [i for i in range(3) if i != a]
        sig_r = 0.5 * (stress[:, lat[0]] + stress[:, lat[1]])
        q = stress[:, a] - sig_r
        p = (stress[:, a] + 2.0 * sig_r) / 3.0
        with np.errstate(divide="ignore", invalid="ignore"):
            qp = np.where(p != 0.0, q / np.where(p != 0.0, p, 1.0), np.nan)
        names = list(self.rows[0][2])
        quants = {k: np.array([r[2][k] for r in self.rows]) for k in names}
        e = quants.get("void_ratio")
        infos = [r[3] for r in self.rows]

        def ints(name):
            return np.array([getattr(i, name) for i in infos], dtype=np.int64)

        return PointResults(
            test=self.test, axis=self.axis,
            eps_a=strain[:, a] - self.strain0[a],
            q=q, p=p,
            eps_v=strain[:, :3].sum(axis=1) - self.strain0[:3].sum(),
            e=e, q_over_p=qp, strain=strain, stress=stress, quantities=quants,
            iterations=ints("iterations"), evaluations=ints("evaluations"),
            events=ints("events"), event_rounds=ints("event_rounds"), cuts=ints("cuts"),
            state=self.driver.state.copy(), initial_state=self.initial_state,
            end_strain=self.driver.strain.copy(),
            meta=dict(self.meta, wall_time_s=time.perf_counter() - self.t0),
        )


def _run_steps(drv: PointDriver, rec: _Recorder, controls) -> None:
    """Run and record the steps; stop early on failure if the options say so."""
    for ctrl in controls:
        try:
            info = drv.step(ctrl)
        except DriverError as exc:
            if not drv.options.stop_on_failure:
                raise
            rec.meta["failed"] = str(exc)
            rec.meta["failed_at_step"] = len(rec.rows)
            return
        rec.add(info)


# --------------------------------------------------------------------------------------
# Input checks
# --------------------------------------------------------------------------------------


def _check_axis(axis: str) -> int:
    if axis not in AXES:
        raise DriverError(f"axis = {axis!r} is not allowed: use one of {', '.join(AXES)}")
    return AXES[axis]


def _check_positive(name: str, value, unit: str = "") -> float:
    """``value`` as a float, finite and > 0, else :class:`DriverError` naming it."""
    return check_positive(name, value, unit, error=DriverError)


def _check_count(name: str, value) -> int:
    """``value`` as an int >= 1, else :class:`DriverError` naming it."""
    return check_count(name, value, error=DriverError)


def _n_increments(eps_a_max: float, d_eps: float) -> int:
    """Number of axial increments of size d_eps to reach eps_a_max (last one may be exact)."""
    n = eps_a_max / d_eps
    n_round = round(n)
    if abs(n - n_round) <= 1e-9 * max(1.0, n):
        return max(1, int(n_round))
    raise DriverError(
        f"eps_a_max = {eps_a_max!r} is not a whole number of increments d_eps = {d_eps!r} "
        f"({n:.6g}); strain = sum of equal increments, as in the FE"
    )


# --------------------------------------------------------------------------------------
# Plots
# --------------------------------------------------------------------------------------


def plot_results(results: Sequence[PointResults], path, labels: Sequence[str] | None = None,
                 title: str | None = None) -> Path:
    """Save q, eps_v, q/p, e against eps_a, q-p and e-log p of several runs (PNG)."""
    from h3d_fenicsx.plotting import plot_triaxial

    labels = labels or [f"{r.test} {r.axis}" for r in results]
    curves = [{"eps_a": r.eps_a, "q": r.q, "p": r.p, "eps_v": r.eps_v, "e": r.e}
              for r in results]
    return plot_triaxial(path, curves, labels, title)

