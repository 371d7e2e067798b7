"""Material-point drivers: homogeneous laboratory tests on any :class:`Material`.

The drivers run one material point through the classical element tests of soil
mechanics -- isotropic compression, drained and undrained (constant volume)
triaxial compression, oedometric compression and a general mixed stress/strain
path -- using only the batched interface of :mod:`h3d_fenicsx.law.material`. They
are the reference the finite element solve is compared with, step for step, so
they follow the FE bookkeeping exactly:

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
``(xx, yy, zz, sqrt2 yz, sqrt2 xz, sqrt2 xy)``. Everything the drivers *report*
or take as soil-mechanics input follows the laboratory convention: compression
positive, tensor (not Mandel, not engineering) shear components, the axial
strain ``eps_a`` counted from the start of the test (for the triaxial tests:
from the start of axial loading), ``q = sigma_a - sigma_r`` and
``p = (sigma_a + 2 sigma_r)/3`` with ``sigma_r`` the mean of the two lateral
stresses (paper section 4, eq. 21 for the link of q/p with a friction angle).
Stresses are in Pa.

Usage from Python::

    from h3d_fenicsx.point.drivers import isotropic_then_drained
    res = isotropic_then_drained(material, p0=200e3, eps_a_max=0.25, d_eps=1e-4)
    res.q, res.eps_v, res.e       # arrays, one entry per step (entry 0 = start)

and from the command line::

    python -m h3d_fenicsx.point.drivers drained --material elastic --p0 200e3 \
        --eps-max 0.01 --d-eps 1e-4 --out results/drained

(``h3d-point`` is the same entry point once the package is installed.)
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from h3d_fenicsx.law import parameters as h3d_parameters
from h3d_fenicsx.law.h3d import H3DMaterial
from h3d_fenicsx.law.material import Material
from h3d_fenicsx.stepping import Attempt, StepController, StepFailure, StepInfo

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
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise DriverError(f"{name} = {value!r} is not a number") from None
    if not (math.isfinite(v) and v > 0.0):
        raise DriverError(f"{name} = {value!r}{unit} is not allowed: it must be finite and > 0")
    return v


def _check_count(name: str, value) -> int:
    if not (isinstance(value, int | np.integer) and value >= 1):
        raise DriverError(f"{name} = {value!r} is not allowed: it must be an integer >= 1")
    return int(value)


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


def _lateral(a: int) -> tuple[int, int]:
    r = [i for i in range(3) if i != a]
    return r[0], r[1]


def _axial_setup(material: Material, state, eps_a_max, d_eps, axis: str,
                 options: DriverOptions | None, strain):
    """The checks and the driver common to the strain-controlled axial tests.

    Returns:
        ``(a, n, opt, drv)``: the axis index, the number of increments, the options and
        the :class:`PointDriver` at the starting state.
    """
    a = _check_axis(axis)
    eps_a_max = _check_positive("eps_a_max", eps_a_max)
    d_eps = _check_positive("d_eps", d_eps)
    n = _n_increments(eps_a_max, d_eps)
    opt = options or DriverOptions()
    return a, n, opt, PointDriver(material, state, opt, strain)


def _shear_control(opt: DriverOptions):
    """Unknown columns / rows for the shear components (zero stress), or none."""
    if opt.shear == "strain" or opt.axisymmetric:
        return [], []
    return [3, 4, 5], [3, 4, 5]


# --------------------------------------------------------------------------------------
# The tests
# --------------------------------------------------------------------------------------


def isotropic_compression(material: Material, p0: float, n_steps: int = 20, state=None,
                          options: DriverOptions | None = None, axis: str = "x1",
                          strain=None) -> PointResults:
    """Isotropic compression to ``p0`` (stress controlled, all six components).

    The mean stress is raised in ``n_steps`` equal increments from the starting
    state (default: the unloaded state, paper section 4.2: meso-structures
    stress-free at alpha0, then isotropic compression to the confining
    pressure); the shear stresses are held at zero.

    Args:
        material: Any :class:`Material`.
        p0: Final isotropic pressure (Pa, compression positive), > 0.
        n_steps: Number of stress increments.
        state: Starting state (default the unloaded state).
        options: :class:`DriverOptions`.
        axis: Axis used for eps_a / q in the record.
        strain: Total strain of ``state`` (material convention), default zero.

    Returns:
        :class:`PointResults`; ``.state`` is the committed state at p0.
    """
    p0 = _check_positive("p0", p0, " Pa")
    n_steps = _check_count("n_steps", n_steps)
    _check_axis(axis)
    opt = options or DriverOptions()
    drv = PointDriver(material, state, opt, strain)
    rec = _Recorder(drv, "isotropic", axis, {"p0": p0, "n_steps": n_steps,
                                              **material.describe()})
    start = -drv.stress.copy()  # soil convention, Mandel
    a = AXES[axis]
    r1, r2 = _lateral(a)
    eye = np.eye(6)
    cols, rows = _shear_control(opt)

    def controls():
        for i in range(1, n_steps + 1):
            # Linear path from the starting stress to (p0, p0, p0, 0, 0, 0).
            s = start + (i / n_steps) * (np.array([p0, p0, p0, 0, 0, 0]) - start)
            if opt.axisymmetric:  # unknowns: axial strain, common lateral strain
                free = np.column_stack([eye[a], eye[r1] + eye[r2]])
                rws = np.vstack([eye[a], 0.5 * (eye[r1] + eye[r2])])
                tgt = -np.array([s[a], 0.5 * (s[r1] + s[r2])])
            else:  # all normal components (and the shear ones unless told) stress controlled
                free = eye[:, [0, 1, 2] + cols]
                rws = eye[[0, 1, 2] + rows]
                tgt = -s[[0, 1, 2] + rows]
            yield StepControl(np.zeros(6), free, rws, tgt, key="isotropic")

    _run_steps(drv, rec, controls())
    return rec.results()


def drained_triaxial(material: Material, state, eps_a_max: float, d_eps: float,
                     axis: str = "x1", confining: float | None = None,
                     options: DriverOptions | None = None, strain=None) -> PointResults:
    """Drained triaxial compression: constant lateral stress, axial strain control.

    Each step prescribes an axial compression increment ``d_eps`` along
    ``axis``; the two lateral normal stresses are held at ``confining`` (and
    the shear stresses at zero, see :class:`DriverOptions`) by Newton on the
    lateral (and shear) strain increments.

    Args:
        material: Any :class:`Material`.
        state: Committed starting state (usually from :func:`isotropic_compression`).
        eps_a_max: Final axial strain from the start of axial loading, > 0.
        d_eps: Axial strain increment per step, > 0; eps_a_max must be a whole
            number of increments.
        axis: Loading axis, ``"x1"``, ``"x2"`` or ``"x3"``.
        confining: Lateral stress (Pa, compression positive) > 0; default the
            mean lateral stress of ``state``.
        options: :class:`DriverOptions`.
        strain: Total strain of ``state`` (material convention).
    """
    a, n, opt, drv = _axial_setup(material, state, eps_a_max, d_eps, axis, options, strain)
    r1, r2 = _lateral(a)
    if confining is None:
        confining = -0.5 * (drv.stress[r1] + drv.stress[r2])
    confining = _check_positive("confining", confining, " Pa")
    ctrl = drained_control(a, d_eps, confining, opt)
    rec = _Recorder(drv, "drained", axis, {"eps_a_max": eps_a_max, "d_eps": d_eps,
                                           "confining": confining, **material.describe()})
    _run_steps(drv, rec, (ctrl for _ in range(n)))
    return rec.results()


def undrained_triaxial(material: Material, state, eps_a_max: float, d_eps: float,
                       axis: str = "x1", options: DriverOptions | None = None,
                       strain=None) -> PointResults:
    """Undrained (constant volume) triaxial compression, axial strain control.

    The volume is held constant (the lateral increments sum to ``d_eps``), the
    two lateral (effective) stresses stay equal to each other (the cell
    pressure and the pore pressure are both isotropic), the shear stresses
    zero. The unknown is the difference of the lateral increments; for an
    isotropic law it stays zero and each lateral increment is ``d_eps / 2``.

    Args: as :func:`drained_triaxial` (no confining pressure).
    """
    a, n, opt, drv = _axial_setup(material, state, eps_a_max, d_eps, axis, options, strain)
    ctrl = undrained_control(a, d_eps, opt)
    rec = _Recorder(drv, "undrained", axis, {"eps_a_max": eps_a_max, "d_eps": d_eps,
                                             **material.describe()})
    _run_steps(drv, rec, (ctrl for _ in range(n)))
    return rec.results()


def drained_control(a: int, d_eps: float, confining: float, opt: DriverOptions,
                    key: str = "drained") -> StepControl:
    """A drained triaxial step: axial compression ``d_eps`` (< 0: extension) along axis
    ``a``, the lateral stresses held at ``confining`` (Pa, compression positive), the
    shear stresses at zero (unless ``opt.shear == "strain"``)."""
    r1, r2 = _lateral(a)
    cols, rows = _shear_control(opt)
    eye = np.eye(6)
    fixed = np.zeros(6)
    fixed[a] = -d_eps
    if opt.axisymmetric:  # one lateral unknown, the mean lateral stress controlled
        return StepControl(fixed, (eye[r1] + eye[r2]).reshape(6, 1),
                           0.5 * (eye[r1] + eye[r2]).reshape(1, 6), [-confining], key=key)
    target = np.array([-confining, -confining] + [0.0] * len(cols))
    return StepControl(fixed, eye[:, [r1, r2] + cols], eye[[r1, r2] + rows, :], target, key=key)


def undrained_control(a: int, d_eps: float, opt: DriverOptions,
                      key: str = "undrained") -> StepControl:
    """An undrained (constant volume) triaxial step: axial compression ``d_eps`` (< 0:
    extension), the lateral increments summing to ``d_eps`` with equal lateral stresses."""
    r1, r2 = _lateral(a)
    fixed = np.zeros(6)
    fixed[a] = -d_eps
    fixed[r1] = fixed[r2] = 0.5 * d_eps
    diff = np.zeros(6)
    diff[r1], diff[r2] = 1.0, -1.0
    cols, rows = _shear_control(opt)
    eye = np.eye(6)
    lead = [] if opt.axisymmetric else [diff]  # axisymmetric: lateral increments equal
    free = np.column_stack(lead + [eye[:, c] for c in cols]) if lead or cols else np.zeros((6, 0))
    rws = np.vstack(lead + [eye[c] for c in rows]) if lead or rows else np.zeros((0, 6))
    return StepControl(fixed, free, rws, np.zeros(len(lead) + len(cols)), key=key)


def deviator_control(a: int, q: float, opt: DriverOptions, confining: float | None = None,
                     key: str = "deviator") -> StepControl:
    """A step that reaches the deviator ``q = sigma_a - sigma_r`` (Pa) exactly.

    Drained (``confining`` given): every stress controlled, the lateral ones at
    ``confining``. Undrained (``confining`` None): at constant volume, the axial strain
    increment (lateral ones -1/2 of it) is the unknown that makes q the target.
    """
    r1, r2 = _lateral(a)
    eye = np.eye(6)
    q_row = -(eye[a] - 0.5 * (eye[r1] + eye[r2]))  # soil q of a Mandel stress
    cols, rows = _shear_control(opt)
    if confining is not None:
        if opt.axisymmetric:
            free = np.column_stack([eye[a], eye[r1] + eye[r2]])
            rws = np.vstack([q_row, 0.5 * (eye[r1] + eye[r2])])
            return StepControl(np.zeros(6), free, rws, [q, -confining], key=key)
        free = eye[:, [a, r1, r2] + cols]
        rws = np.vstack([q_row, eye[r1], eye[r2]] + [eye[c] for c in rows])
        return StepControl(np.zeros(6), free, rws, [q, -confining, -confining] + [0.0] * len(cols),
                           key=key)
    along = -eye[a] + 0.5 * (eye[r1] + eye[r2])  # axial compression at constant volume
    diff = eye[r1] - eye[r2]
    lead = [along] if opt.axisymmetric else [along, diff]
    free = np.column_stack(lead + [eye[:, c] for c in cols])
    rws = np.vstack([q_row] + ([] if opt.axisymmetric else [diff]) + [eye[c] for c in rows])
    return StepControl(np.zeros(6), free, rws, [q] + [0.0] * (len(lead) - 1 + len(cols)), key=key)


def oedometric_compression(material: Material, state, eps_a_max: float, d_eps: float,
                           axis: str = "x1", options: DriverOptions | None = None,
                           strain=None) -> PointResults:
    """Oedometric compression: axial strain control, lateral strains zero.

    Shear stresses are held at zero (shear strains free) unless
    ``options.shear == "strain"``.

    Args: as :func:`drained_triaxial` (no confining pressure).
    """
    a, n, opt, drv = _axial_setup(material, state, eps_a_max, d_eps, axis, options, strain)
    inc = [0.0] * 6
    inc[a] = -d_eps
    cols, _ = _shear_control(opt)
    for c in cols:
        inc[c] = None
    ctrl = component_control(inc, np.zeros(6), key="oedometric")
    rec = _Recorder(drv, "oedometric", axis, {"eps_a_max": eps_a_max, "d_eps": d_eps,
                                              **material.describe()})
    _run_steps(drv, rec, (ctrl for _ in range(n)))
    return rec.results()


@dataclass
class PathSegment:
    """A segment of a general mixed path, soil convention (compression positive).

    Per component (order xx, yy, zz, yz, xz, xy; tensor shear components):
    ``control[i] == "e"``: ``values[i]`` is the strain increment per step;
    ``control[i] == "s"``: ``values[i]`` is the stress reached at the end of the
    segment (approached linearly over its steps).

    Attributes:
        control: Six characters ``"e"`` / ``"s"`` (a string such as ``"esseee"``).
        values: Six numbers.
        n_steps: Number of steps of the segment.
    """

    control: str
    values: Sequence[float]
    n_steps: int = 1

    def __post_init__(self):
        if len(self.control) != 6 or any(c not in "es" for c in self.control):
            raise DriverError(
                f"control = {self.control!r} is not allowed: six characters 'e' (strain "
                f"increment) or 's' (stress target), in the order {', '.join(COMPONENTS)}")
        if len(self.values) != 6 or not all(math.isfinite(float(v)) for v in self.values):
            raise DriverError(f"values = {list(self.values)!r}: need six finite numbers")
        _check_count("n_steps", self.n_steps)


def mixed_path(material: Material, state, segments: Sequence[PathSegment], axis: str = "x1",
               options: DriverOptions | None = None, strain=None) -> PointResults:
    """A general mixed stress/strain path, one :class:`PathSegment` after another.

    Args:
        material: Any :class:`Material`.
        state: Committed starting state (None: the unloaded state).
        segments: The path.
        axis: Axis used for eps_a / q in the record.
        options: :class:`DriverOptions` (``shear`` is ignored: the segment says).
        strain: Total strain of ``state`` (material convention).
    """
    _check_axis(axis)
    if not segments:
        raise DriverError("segments is empty: give at least one PathSegment")
    opt = options or DriverOptions()
    drv = PointDriver(material, state, opt, strain)
    rec = _Recorder(drv, "mixed", axis, {"segments": [(s.control, list(s.values), s.n_steps)
                                                      for s in segments],
                                         **material.describe()})
    soil_to_mandel = 1.0 / _TO_SOIL
    for k, seg in enumerate(segments):
        vals = np.array([float(v) for v in seg.values]) * soil_to_mandel
        start = drv.stress.copy()
        inc = [vals[c] if seg.control[c] == "e" else None for c in range(6)]
        ctrls = (component_control(inc, start + (i / seg.n_steps) * (vals - start),
                                   key=f"mixed{k}") for i in range(1, seg.n_steps + 1))
        _run_steps(drv, rec, ctrls)
        if "failed" in rec.meta:
            break
    return rec.results()


def isotropic_then_drained(material: Material, p0: float, eps_a_max: float, d_eps: float,
                           axis: str = "x1", n_iso: int = 20,
                           options: DriverOptions | None = None) -> PointResults:
    """Isotropic compression to ``p0``, then drained triaxial to ``eps_a_max``.

    The function the FE comparison calls: same increments ``d_eps`` (strain =
    sum of increments), same event loop, record entry ``i`` = the committed
    state after axial increment ``i`` (entry 0 = end of the isotropic stage).

    Args:
        material: Any :class:`Material` (3D-H in event mode for the event loop).
        p0: Confining pressure (Pa), > 0.
        eps_a_max: Final axial strain, > 0.
        d_eps: Axial strain increment, > 0.
        axis: Loading axis.
        n_iso: Stress increments of the isotropic stage.
        options: :class:`DriverOptions`.

    Returns:
        The drained :class:`PointResults`; ``.preload`` holds the isotropic stage
        and ``.initial_state`` the state at p0.
    """
    _check_axis(axis)
    p0 = _check_positive("p0", p0, " Pa")
    _check_positive("eps_a_max", eps_a_max)
    _check_positive("d_eps", d_eps)
    iso = isotropic_compression(material, p0, n_iso, options=options, axis=axis)
    if "failed" in iso.meta:
        raise DriverError(f"isotropic compression to p0 = {p0!r} Pa failed: {iso.meta['failed']}")
    res = drained_triaxial(material, iso.state, eps_a_max, d_eps, axis, confining=p0,
                           options=options, strain=iso.end_strain)
    res.preload = iso
    res.meta["p0"] = p0
    res.meta["n_iso"] = n_iso
    return res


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


# --------------------------------------------------------------------------------------
# Command line
# --------------------------------------------------------------------------------------

TESTS = ("isotropic", "drained", "undrained", "oedometric", "mixed", "cyclic", "path")

#: The help text on the ``axisym:`` orientation sets (``--help`` epilog).
_AXISYM_HELP = (
    "Orientation sets 'axisym:NPHIxNPSI' (one theta value, the stress averaged over "
    "theta) are valid only for loading axisymmetric about x1; with them the command line "
    "switches the drivers' axisymmetric path on (DriverOptions(axisymmetric=True): one "
    "lateral unknown, shear strains held at zero; the shear stresses then vanish by "
    "symmetry, so --shear stress and --shear strain give the same answer). Refused with "
    "such a set: --axis other than x1, and a 'mixed' path that is not axisymmetric about "
    "x1 (a shear component other than e:0, yy and zz not the same strain increment) or "
    "that controls the lateral stresses (yy=zz=s:..., which the axisymmetric path of "
    "'mixed' does not provide: use 'drained' or a full set such as turned:16x16x16+sym). "
    "Every value is checked before the run: a bad one (also a NaN) exits with status 2 "
    "and a message naming it; a run that does not converge exits with status 1.")


def make_h3d_material(params=None, event_mode: bool = True, **kwargs) -> H3DMaterial:
    """The 3D-H material (event mode on by default, for the drivers' event loop).

    Args:
        params: An ``H3DParameters`` (default: the shipped default set).
        event_mode: Freeze the buckled set within a step and report events.
        **kwargs: Passed to ``H3DMaterial``.
    """
    if params is None:
        params = h3d_parameters.default_parameters()
    return H3DMaterial(params, event_mode=event_mode, **kwargs)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``python -m h3d_fenicsx.point.drivers``."""
    p = argparse.ArgumentParser(
        prog="h3d-point",
        description="Material-point tests (compression positive, stresses in Pa). Every "
                    "test starts with an isotropic compression to --p0 ('mixed': unless "
                    "--no-preload); writes PREFIX.csv (one row per step, full precision) "
                    "and PREFIX.png.",
        epilog=_AXISYM_HELP)
    p.add_argument("test", choices=TESTS,
                   help="the test to run ('cyclic': triaxial cycles, see the cyclic options; "
                        "'path': a staged programme from FILE)")
    p.add_argument("file", nargs="?", default=None,
                   help="path: the programme, a TOML file of [[stage]] tables (type = "
                        "isotropic | drained | undrained; p, q in Pa or eps_a; d_eps; see "
                        "h3d_fenicsx.point.paths); its isotropic stage replaces --p0")
    p.add_argument("--material", choices=("h3d", "elastic"), default="h3d",
                   help="constitutive law (default: h3d with the calibrated defaults)")
    p.add_argument("--young", type=float, default=100e6, help="elastic: E in Pa")
    p.add_argument("--poisson", type=float, default=0.25, help="elastic: Poisson ratio")
    p.add_argument("--p0", type=float, default=200e3,
                   help="confining / isotropic pressure in Pa (default 200e3)")
    p.add_argument("--n-iso", type=int, default=20, help="stress increments to reach p0")
    p.add_argument("--axis", default="x1",
                   help="loading axis: x1, x2 or x3 (axisym: orientation sets: x1 only)")
    p.add_argument("--eps-max", type=float, default=0.25, help="final axial strain")
    p.add_argument("--d-eps", type=float, default=1e-4, help="axial strain increment")
    p.add_argument("--set", action="append", default=[], metavar="COMP=e:VAL|s:VAL",
                   help="mixed: per component (xx yy zz yz xz xy; tensor components, "
                        "compression positive) a strain increment per step (e) or a stress "
                        "target in Pa reached at the last step (s); unset components: e:0")
    p.add_argument("--steps", type=int, default=100, help="mixed: number of steps")
    p.add_argument("--no-preload", action="store_true",
                   help="mixed: start from the unloaded state instead of p0")
    p.add_argument("--tol", type=float, default=1e-8, help="relative stress tolerance")
    p.add_argument("--max-iter", type=int, default=25, help="Newton iterations per attempt")
    p.add_argument("--shear", choices=("stress", "strain"), default="stress",
                   help="hold shear stresses (default) or shear strains at zero (the same "
                        "with an axisym: orientation set, see below)")
    p.add_argument("--progress", type=int, default=None, metavar="N",
                   help="print a progress line every N steps")
    p.add_argument("--out", default=None,
                   help="output prefix: writes PREFIX.csv and PREFIX.png (default h3d-<test>); "
                        "its folder is created and must be writable")
    p.add_argument("--no-png", action="store_true", help="do not write the PNG")
    c = p.add_argument_group(
        "cyclic", "triaxial cycles after the isotropic compression to --p0, between two "
                  "deviator stresses (--q-max, --q-min) or two axial strains (--eps-max, "
                  "--eps-min; from the start of the cycles), each branch in increments "
                  "--d-eps and ending exactly on its limit")
    c.add_argument("--cycles", type=int, default=10, help="number of cycles")
    c.add_argument("--undrained", action="store_true",
                   help="undrained (constant volume) cycles; default drained")
    c.add_argument("--q-max", type=float, default=None, help="upper deviator stress (Pa)")
    c.add_argument("--q-min", type=float, default=None, help="lower deviator stress (Pa)")
    c.add_argument("--eps-min", type=float, default=None,
                   help="lower axial strain; with it, --eps-max is the upper one")
    h3d_parameters.add_arguments(p)
    return p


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


def check_writable_folder(folder: Path, what: str) -> None:
    """Create ``folder`` (and its parents) if needed and check a file can be written there.

    Args:
        folder: The folder.
        what: The option and value the folder comes from, for the message, e.g.
            ``"out = 'results/x'"``.

    Raises:
        ValueError: The folder cannot be created or written (the message names it).
    """
    import os
    import tempfile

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


def _parse_sets(items: list[str]) -> tuple[list[str], list[float]]:
    """The ``--set`` options as per-component controls and values (finite, checked)."""
    control, values = ["e"] * 6, [0.0] * 6
    for item in items:
        try:
            comp, spec = item.split("=", 1)
            kind, val = spec.split(":", 1)
            i = COMPONENTS.index(comp.strip())
            if kind not in ("e", "s"):
                raise ValueError
            control[i], values[i] = kind, float(val)
        except ValueError:
            raise DriverError(
                f"--set {item!r} is not understood: use COMP=e:VALUE or COMP=s:VALUE with "
                f"COMP one of {', '.join(COMPONENTS)}") from None
        if not math.isfinite(values[i]):
            raise DriverError(f"--set {item!r} is not allowed: the value must be finite")
    return control, values


@dataclass
class _CliPlan:
    """A checked command line: everything the run needs, built before any work."""

    material: Material
    options: DriverOptions
    csv_path: Path
    png_path: Path | None
    segment: PathSegment | None = None
    stages: list | None = None


def _check_axisymmetric(args: argparse.Namespace, name: str, control, values) -> None:
    """Refuse what an ``axisym:`` orientation set ``name`` cannot do (see ``_AXISYM_HELP``)."""
    why = (f"is not allowed with orientations = {name!r}: an axisym: set is valid only for "
           "loading axisymmetric about x1")
    if args.axis != "x1":
        raise DriverError(f"axis = {args.axis!r} {why}; use --axis x1 or a full set "
                          "(e.g. turned:16x16x16+sym)")
    if args.test != "mixed":
        return
    for i in (3, 4, 5):
        if control[i] != "e" or values[i] != 0.0:
            raise DriverError(
                f"--set {COMPONENTS[i]}={control[i]}:{values[i]!r} {why}: the shear components "
                "must stay e:0")
    lateral = f"--set yy={control[1]}:{values[1]!r} with zz={control[2]}:{values[2]!r}"
    if control[1] != control[2] or values[1] != values[2]:
        raise DriverError(f"{lateral} {why}: yy and zz must be the same")
    if control[1] == "s":
        raise DriverError(
            f"{lateral} is not allowed with orientations = {name!r}: the axisymmetric path "
            "of 'mixed' prescribes the lateral strains; for a lateral stress use the "
            "'drained' test or a full set (e.g. turned:16x16x16+sym)")


def _check_cli(args: argparse.Namespace) -> _CliPlan:
    """Check every option and build the material; raise naming the first bad value.

    Cheap: no step of the law is run and no output written (the output folder is
    created and a probe file written and removed in it); the 3D-H material, whose
    orientation set may take seconds to build, comes last.
    """
    import dataclasses

    from h3d_fenicsx.law.elastic import LinearElastic
    from h3d_fenicsx.law.orientations import ALIASES

    _check_positive("p0", args.p0, " Pa")
    _check_count("n_iso", args.n_iso)
    eps_max = _check_positive("eps_max", args.eps_max)
    d_eps = _check_positive("d_eps", args.d_eps)
    if args.test in ("drained", "undrained", "oedometric"):
        _n_increments(eps_max, d_eps)  # a whole number of increments
    _check_count("steps", args.steps)
    _check_count("max_iter", args.max_iter)
    if args.progress is not None:
        _check_count("progress", args.progress)
    _check_axis(args.axis)
    control, values = _parse_sets(args.set)
    # Both laws' options are checked whichever is used: a bad value is never ignored.
    elastic = LinearElastic(args.young, args.poisson)
    params = parameters_from_cli(args)
    h3d = args.material == "h3d"
    name = params.orientations
    axisymmetric = h3d and ALIASES.get(name, name).startswith("axisym:")
    if axisymmetric:
        _check_axisymmetric(args, name, control, values)
    opt = DriverOptions(tol=args.tol, max_iter=args.max_iter, shear=args.shear,
                        progress_every=args.progress,  # sub-steps: --substeps (parameters)
                        axisymmetric=axisymmetric)
    segment = (PathSegment("".join(control), values, args.steps) if args.test == "mixed"
               else None)
    stages = _programme_stages(args) if args.test in ("cyclic", "path") else None
    out = args.out if args.out else f"h3d-{args.test}"
    prefix = Path(out)
    if prefix.name in ("", ".", ".."):
        raise DriverError(f"out = {out!r} is not allowed: it must end in a file name prefix")
    csv_path = prefix.with_name(prefix.name + ".csv")
    png_path = None if args.no_png else prefix.with_name(prefix.name + ".png")
    if png_path is not None:
        import importlib.util

        if importlib.util.find_spec("matplotlib") is None:
            raise DriverError("the PNG needs matplotlib, which is not installed: install it "
                              "(pip install matplotlib) or pass --no-png")
    check_writable_folder(prefix.parent, f"out = {out!r}")
    for path in (csv_path, png_path):
        if path is not None and path.is_dir():
            raise DriverError(f"out = {out!r} is not allowed: {str(path)!r} is a folder")
    material = make_h3d_material(params) if h3d else elastic
    if h3d and material.orientations.axisymmetric != axisymmetric:  # the set says
        if material.orientations.axisymmetric:
            _check_axisymmetric(args, name, control, values)
        opt = dataclasses.replace(opt, axisymmetric=material.orientations.axisymmetric)
    return _CliPlan(material, opt, csv_path, png_path, segment, stages)


def _programme_stages(args: argparse.Namespace) -> list:
    """The stages of ``cyclic`` (from the options) or ``path`` (from the file), checked."""
    from h3d_fenicsx.point import paths

    if args.test == "path":
        if args.file is None:
            raise DriverError("path: give the programme file, e.g. 'path programme.toml'")
        stages, axis = paths.load_programme(args.file)
        if axis != args.axis and args.axis != "x1":
            raise DriverError(f"axis = {args.axis!r} differs from the programme's {axis!r}")
        args.axis = axis
        return stages
    if args.file is not None:
        raise DriverError(f"file = {args.file!r} is not allowed with 'cyclic' (only 'path')")
    for name in ("q_max", "q_min", "eps_min"):
        v = getattr(args, name)
        if v is not None and not math.isfinite(v):
            raise DriverError(f"{name} = {v!r} is not allowed: it must be finite")
    by_strain = args.eps_min is not None
    stages = paths.cyclic_stages(
        _check_count("cycles", args.cycles), drained=not args.undrained,
        q_max=args.q_max, q_min=args.q_min,
        eps_max=args.eps_max if by_strain else None, eps_min=args.eps_min,
        d_eps=args.d_eps)
    return [paths.Stage("isotropic", p=args.p0, n_steps=args.n_iso), *stages]


def run_cli(args: argparse.Namespace, log: Callable[[str], None] = print) -> PointResults:
    """Run the test described by parsed ``args``; write CSV/PNG; return the results.

    Every option is checked first (:func:`_check_cli`), before any step of the law.

    Raises:
        DriverError, ValueError: A bad option (the message names it).
        ConvergenceError: The run did not converge.
    """
    plan = _check_cli(args)
    material, opt = plan.material, plan.options
    if plan.stages is not None:
        return _run_programme_cli(args, plan, log)
    if args.test == "mixed":
        state, strain = None, None
        if not args.no_preload:
            iso = isotropic_compression(material, args.p0, args.n_iso, options=opt,
                                        axis=args.axis)
            state, strain = iso.state, iso.end_strain
        res = mixed_path(material, state, [plan.segment], args.axis, opt, strain)
    else:
        iso = isotropic_compression(material, args.p0, args.n_iso, options=opt, axis=args.axis)
        strain = iso.end_strain
        if args.test == "isotropic":
            res = iso
        elif args.test == "drained":
            res = drained_triaxial(material, iso.state, args.eps_max, args.d_eps, args.axis,
                                   args.p0, opt, strain)
        elif args.test == "undrained":
            res = undrained_triaxial(material, iso.state, args.eps_max, args.d_eps, args.axis,
                                     opt, strain)
        else:
            res = oedometric_compression(material, iso.state, args.eps_max, args.d_eps,
                                         args.axis, opt, strain)
        if res is not iso:
            res.preload = iso
    csv_path = res.to_csv(plan.csv_path)
    log(f"wrote {csv_path}")
    if plan.png_path is not None:
        png = res.plot(plan.png_path, title=f"{args.test} ({args.material}, axis {args.axis})")
        log(f"wrote {png}")
    return res


def _run_programme_cli(args: argparse.Namespace, plan: _CliPlan, log) -> PointResults:
    """``cyclic`` and ``path``: run the stages, write the CSV (with a ``stage`` column) and
    the PNG (cyclic: q-eps_a loops, q-p, p or eps_v per cycle; path: the six panels)."""
    import dataclasses

    from h3d_fenicsx.plotting import plot_cycles
    from h3d_fenicsx.point import paths

    opt = dataclasses.replace(plan.options, stop_on_failure=True)  # keep what was done
    res = paths.run_programme(plan.material, plan.stages, args.axis, opt, test=args.test)
    csv_path = res.to_csv(plan.csv_path)
    log(f"wrote {csv_path}")
    if plan.png_path is not None:
        title = f"{args.test} ({args.material}, axis {args.axis})"
        if args.test == "cyclic":
            cycle = np.where(res.stage >= 2, res.stage // 2, 0)
            png = plot_cycles(plan.png_path, res.eps_a, res.q, res.p, res.eps_v, cycle,
                              drained=not args.undrained, title=title)
        else:
            png = res.plot(plan.png_path, title=title)
        log(f"wrote {png}")
    if "failed" in res.meta:
        raise ConvergenceError(f"{res.meta['failed']} (the steps before it are in "
                               f"{str(csv_path)!r})")
    return res


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``h3d-point`` / ``python -m h3d_fenicsx.point.drivers``.

    Returns:
        0 on success, 2 for a bad option (argparse's own errors included; the last
        line of stderr names the value), 1 for a run that did not converge.
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        run_cli(args)
    except ConvergenceError as exc:
        print(f"h3d-point: error: {exc}", file=sys.stderr)
        return 1
    except (DriverError, ValueError) as exc:
        print(f"h3d-point: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    # Run the imported module's main (not this __main__ copy), so that its exception
    # classes are the ones the rest of the package raises.
    from h3d_fenicsx.point import drivers as _drivers

    sys.exit(_drivers.main())
