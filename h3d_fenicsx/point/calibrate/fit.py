"""The fit: weighted least squares of the normalised residuals of all tests.

:class:`Calibration` evaluates the residuals at parameter vectors (the model runs of all
tests in one parallel batch, cached) and their finite-difference Jacobian;
:meth:`Calibration.run` makes the start check, the optional global stage
(:func:`scipy.optimize.differential_evolution`), the local fit
(:func:`scipy.optimize.least_squares`, trust-region reflective, with bounds), the standard
errors (:func:`standard_errors`) and the check at the optimum with the default orientation
set, into a :class:`CalibrationResult`.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence

import numpy as np

from h3d_fenicsx.law.parameters import H3DParameters
from h3d_fenicsx.point.calibrate.compare import model_curve, residuals, test_errors
from h3d_fenicsx.point.calibrate.fit_parameters import FitParameter, apply_values
from h3d_fenicsx.point.calibrate.runs import ModelRunner, run_spec, simulate
from h3d_fenicsx.point.calibrate.settings import CalibrationError, FitSettings
from h3d_fenicsx.point.calibrate.targets import ObjectiveOptions, Target, prepare_target
from h3d_fenicsx.point.labdata import LabTest


@dataclasses.dataclass
class HistoryRow:
    evaluation: int
    stage: str
    objective: float
    best: float
    values: tuple[float, ...]
    wall_s: float


@dataclasses.dataclass
class CalibrationResult:
    """Everything the outputs are made of."""

    tests: list[LabTest]
    targets: list[Target]
    fit: list[FitParameter]
    base: H3DParameters
    fitted: H3DParameters
    values: np.ndarray
    start_objective: float
    objective: float
    std_errors: np.ndarray
    std_errors_stat: np.ndarray
    roughness: float
    s2: float
    identifiable: list[str]
    runs: list[dict]
    curves: list[dict | None]
    errors: list[dict[str, float]]
    start_errors: list[dict[str, float]]
    history: list[HistoryRow]
    settings: FitSettings
    options: ObjectiveOptions
    timings: dict[str, float]
    message: str
    n_evaluations: int
    check_runs: list[dict | None] = dataclasses.field(default_factory=list)
    check_errors: list[dict | None] = dataclasses.field(default_factory=list)
    check_objective: float = math.nan
    warnings: list[str] = dataclasses.field(default_factory=list)


class Calibration:
    """A least-squares fit of the 3D-H parameters to laboratory tests.

    Args:
        tests: The laboratory tests.
        fit: The fitted parameters (:func:`make_fit_parameters`).
        base: Every other parameter (and the starting values).
        options: :class:`ObjectiveOptions`.
        settings: :class:`FitSettings`.
        log: Where progress lines go (None: silent).
    """

    def __init__(self, tests: Sequence[LabTest], fit: Sequence[FitParameter], base: H3DParameters,
                 options: ObjectiveOptions | None = None, settings: FitSettings | None = None,
                 log: Callable[[str], None] | None = print):
        if not tests:
            raise CalibrationError("no test files given")
        self.tests = list(tests)
        self.fit = list(fit)
        self.base = base
        self.options = options or ObjectiveOptions()
        self.settings = settings or FitSettings()
        self.log = log
        self.targets = [prepare_target(t, self.options) for t in self.tests]
        self.specs = [run_spec(tg, self.options, self.settings) for tg in self.targets]
        self._cache: dict[tuple[float, ...], tuple[np.ndarray, list[dict]]] = {}
        self.history: list[HistoryRow] = []
        self._best = math.inf
        self._t0 = time.perf_counter()
        self._stage = "start"
        self._budget = 0
        self._stage_evals = 0
        self._stage_t0 = time.perf_counter()
        self.runner: ModelRunner | None = None
        self.n_tests = len(self.tests)
        self.model_seconds = 0.0  # sum of the runs' own wall times

    # -- parameter vectors --------------------------------------------------------------
    def values_of(self, u: Sequence[float]) -> tuple[float, ...]:
        return tuple(p.from_unit(v) for p, v in zip(self.fit, u, strict=True))

    def params_of(self, values: Sequence[float]) -> H3DParameters:
        return apply_values(self.base, [p.name for p in self.fit], values)

    # -- evaluations --------------------------------------------------------------------
    def evaluate(self, us: Sequence[Sequence[float]]) -> list[np.ndarray]:
        """Residual vectors at several unit-scaled points (model runs in parallel)."""
        keys = [self.values_of(u) for u in us]
        todo = []
        for k in keys:
            if k not in self._cache and k not in todo:
                todo.append(k)
        if todo:
            tasks = []
            for k in todo:
                pd = self.params_of(k).to_dict()
                tasks.extend((spec, pd) for spec in self.specs)
            t0 = time.perf_counter()
            runs = self.runner.map(tasks) if self.runner else [simulate(*t) for t in tasks]
            dt = time.perf_counter() - t0
            self.model_seconds += sum(float(r.get("wall_s", 0.0)) for r in runs)
            for i, k in enumerate(todo):
                rs = runs[i * self.n_tests:(i + 1) * self.n_tests]
                r = self._residuals(rs)
                self._cache[k] = (r, rs)
                f = float(np.dot(r, r))
                self._best = min(self._best, f)
                self._stage_evals += 1
                self.history.append(HistoryRow(len(self.history) + 1, self._stage, f, self._best,
                                               k, time.perf_counter() - self._t0))
                self._progress(f, k, dt / len(todo))
        return [self._cache[k][0] for k in keys]

    def _residuals(self, runs: list[dict]) -> np.ndarray:
        parts = [residuals(tg, model_curve(run, self.options.strain_measure))
                 for tg, run in zip(self.targets, runs, strict=True)]
        return np.concatenate(parts) / math.sqrt(self.n_tests)

    def _progress(self, f: float, values, dt_eval: float) -> None:
        if self.log is None:
            return
        elapsed = time.perf_counter() - self._t0
        left = max(self._budget - self._stage_evals, 0)
        rate = (time.perf_counter() - self._stage_t0) / max(self._stage_evals, 1)
        vals = " ".join(f"{p.name}={v:.5g}" for p, v in zip(self.fit, values, strict=True))
        self.log(f"eval {len(self.history):4d} [{self._stage}] F = {f:.6f}  best = {self._best:.6f}"
                 f"  {vals}  {dt_eval:5.1f} s/eval  elapsed {elapsed:6.0f} s  left <= "
                 f"{left * rate:5.0f} s")

    def _set_stage(self, stage: str, budget: int) -> None:
        self._stage, self._budget, self._stage_evals = stage, budget, 0
        self._stage_t0 = time.perf_counter()

    def fun(self, u) -> np.ndarray:
        return self.evaluate([u])[0]

    def jac(self, u) -> np.ndarray:
        """Finite-difference Jacobian in the unit variables, all columns in one parallel batch.

        ``central`` (default): ``(r(u + h e_j) - r(u - h e_j)) / 2h``, one-sided (forward or
        backward) at a bound; ``forward``: ``(r(u + h e_j) - r(u)) / h`` (backward at the
        upper bound). ``h = diff_step``: large enough to step over the jitter of the
        objective (buckling events), which smaller steps mistake for slopes.
        """
        u = np.asarray(u, dtype=float)
        h = self.settings.diff_step
        central = self.settings.jacobian == "central"
        r0 = self.fun(u)
        points, plan = [], []
        for j in range(len(u)):
            up, down = u[j] + h <= 1.0, u[j] - h >= 0.0
            if central and up and down:
                for s in (h, -h):
                    v = u.copy()
                    v[j] += s
                    points.append(v)
                plan.append(("c", len(points) - 2))
            else:
                v = u.copy()
                s = h if up else -h
                v[j] += s
                points.append(v)
                plan.append((s, len(points) - 1))
        rs = self.evaluate(points)
        cols = []
        for kind, k in plan:
            if kind == "c":
                cols.append((rs[k] - rs[k + 1]) / (2.0 * h))
            else:
                cols.append((rs[k] - r0) / kind)
        return np.column_stack(cols)

    def roughness(self, u, jac) -> float:
        """Roughness of the objective at ``u``: the largest deviation of F from its
        Gauss-Newton model ``|r + J du|^2`` at steps of a tenth of ``diff_step``.

        At such steps the smooth change of F is small, so what remains is the jitter of a
        law whose response changes in small jumps (buckling events moving from one load step
        to the next as the parameters change).
        """
        u = np.asarray(u, dtype=float)
        h = 0.1 * self.settings.diff_step
        r0 = self.fun(u)
        points, steps = [], []
        for j in range(len(u)):
            s = h if u[j] + h <= 1.0 else -h
            v = u.copy()
            v[j] += s
            points.append(v)
            steps.append(s)
        rs = self.evaluate(points)
        dev = [abs(float(np.dot(r, r)) - float(np.dot(r0 + s * jac[:, j], r0 + s * jac[:, j])))
               for j, (r, s) in enumerate(zip(rs, steps, strict=True))]
        return max(dev) if dev else 0.0

    def objective_many(self, us: np.ndarray) -> np.ndarray:
        """F at the columns of ``us`` (shape (n, S)), for the vectorised global stage."""
        us = np.atleast_2d(np.asarray(us, dtype=float))
        if us.shape[0] != len(self.fit):
            us = us.T
        rs = self.evaluate([np.clip(us[:, k], 0.0, 1.0) for k in range(us.shape[1])])
        return np.array([float(np.dot(r, r)) for r in rs])

    # -- the fit ------------------------------------------------------------------------
    def run(self) -> CalibrationResult:
        """Start check, optional global stage, local least squares, the check at the optimum."""
        from scipy.optimize import differential_evolution, least_squares

        st = self.settings
        timings: dict[str, float] = {}
        warnings: list[str] = []
        u0 = np.array([p.to_unit(p.start) for p in self.fit])
        with ModelRunner(st.jobs) as runner:
            self.runner = runner
            t = time.perf_counter()
            self._set_stage("start", 1)
            r_start = self.evaluate([u0])[0]
            start_runs = self._cache[self.values_of(u0)][1]
            for run in start_runs:
                if run.get("domain"):
                    raise CalibrationError(run["domain"] + " (at the starting parameters)")
                if run.get("error"):
                    raise CalibrationError(f"the model cannot be run at the starting parameters: "
                                           f"{run['error']}")
            f_start = float(np.dot(r_start, r_start))
            timings["start_s"] = time.perf_counter() - t
            u_local = u0
            if st.global_stage:
                t = time.perf_counter()
                n = len(self.fit)
                gens = st.de_maxiter + 1
                self._set_stage("global", st.de_popsize * n * gens)
                de = differential_evolution(
                    self.objective_many, [(0.0, 1.0)] * n, seed=st.seed, popsize=st.de_popsize,
                    maxiter=st.de_maxiter, tol=1e-3, polish=False, init="latinhypercube",
                    vectorized=True, updating="deferred", x0=u0)
                # the best point seen (DE's own best, or the start if that was better)
                best_u = de.x if de.fun <= f_start else u0
                u_local = np.clip(best_u, 0.0, 1.0)
                timings["global_s"] = time.perf_counter() - t
            t = time.perf_counter()
            per_jac = len(self.fit) * (2 if st.jacobian == "central" else 1)
            self._set_stage("local", st.max_evals * (1 + per_jac))
            ls = least_squares(self.fun, u_local, jac=self.jac, bounds=(0.0, 1.0), method="trf",
                               x_scale=1.0, ftol=st.ftol, xtol=st.xtol, gtol=1e-8,
                               max_nfev=st.max_evals)
            timings["local_s"] = time.perf_counter() - t
            # the optimiser's answer (its last accepted point: the best of its iterates; a
            # Jacobian probe may be lower by the objective's jitter, which is not a better fit)
            u_best = np.asarray(ls.x, dtype=float)
            values = np.array(self.values_of(u_best))
            r_best, runs = self._cache[tuple(values)]
            f_best = float(np.dot(r_best, r_best))
            self._set_stage("errors", len(self.fit))
            jac = self.jac(u_best)  # cached: least squares asked for it at its last point
            rough = self.roughness(u_best, jac)
            se, se_stat, ident, w = standard_errors(jac, r_best, self.fit, values, rough)
            warnings.extend(w)
            timings["errors_s"] = time.perf_counter() - t - timings["local_s"]
            for run in runs:
                if run.get("domain"):
                    warnings.append("at the optimum " + run["domain"] + "; run from the domain end")
                if run.get("failed"):
                    warnings.append(f"at the optimum a model run stopped early: {run['failed']}")
            fitted = self.params_of(values)
            curves = [model_curve(r, self.options.strain_measure) for r in runs]
            errors = [test_errors(tg, c) for tg, c in zip(self.targets, curves, strict=True)]
            start_curves = [model_curve(r, self.options.strain_measure) for r in start_runs]
            start_errors = [test_errors(tg, c)
                            for tg, c in zip(self.targets, start_curves, strict=True)]
            result = CalibrationResult(
                tests=self.tests, targets=self.targets, fit=self.fit, base=self.base,
                fitted=fitted, values=values, start_objective=f_start, objective=f_best,
                std_errors=se, std_errors_stat=se_stat, roughness=rough,
                s2=residual_variance(r_best, jac),
                identifiable=ident,
                runs=runs, curves=curves, errors=errors,
                start_errors=start_errors, history=self.history, settings=st,
                options=self.options, timings=timings, message=str(ls.message),
                n_evaluations=len(self.history), warnings=warnings)
            if st.check:
                t = time.perf_counter()
                self._check(result, runner)
                timings["check_s"] = time.perf_counter() - t
            self.runner = None
        timings["total_s"] = time.perf_counter() - self._t0
        timings["model_runs_cpu"] = self.model_seconds
        return result

    def _check(self, result: CalibrationResult, runner: ModelRunner) -> None:
        """Re-run the tests at the optimum with the default orientation set (general path)."""
        st = self.settings
        n = self.n_tests if st.check_tests is None else min(st.check_tests, self.n_tests)
        idx = _spread(n, self.n_tests)
        if not idx:
            return
        if self.log:
            self.log(f"check: {len(idx)} test(s) with orientation set {st.check_orientations!r} "
                     "(general path, along x1)")
        pd = result.fitted.to_dict()
        specs = [dataclasses.replace(self.specs[i], orientations=st.check_orientations,
                                     axisymmetric=st.check_orientations.startswith("axisym"))
                 for i in idx]
        runs = runner.map([(s, pd) for s in specs])
        result.check_runs = [None] * self.n_tests
        result.check_errors = [None] * self.n_tests
        fsum = 0.0
        for i, run in zip(idx, runs, strict=True):
            c = model_curve(run, self.options.strain_measure)
            result.check_runs[i] = run
            result.check_errors[i] = test_errors(self.targets[i], c)
            fsum += result.check_errors[i]["objective"]
        # objective of the checked tests with each set (same tests, same normalisation)
        result.check_objective = fsum / len(idx)
        result.timings["check_fast_objective"] = float(
            np.mean([result.errors[i]["objective"] for i in idx]))


def _spread(n: int, total: int) -> list[int]:
    """``n`` indices spread over ``range(total)`` (all if n >= total)."""
    if n >= total:
        return list(range(total))
    if n <= 0:
        return []
    return sorted({int(round(k * (total - 1) / max(n - 1, 1))) for k in range(n)})


def residual_variance(r: np.ndarray, jac: np.ndarray) -> float:
    """``sum r^2 / (m - n)``, m the residuals of non-zero weight, n the parameters."""
    m = int(np.count_nonzero((r != 0.0) | np.any(jac != 0.0, axis=1)))
    return float(np.dot(r, r)) / max(m - jac.shape[1], 1)


def standard_errors(jac: np.ndarray, r: np.ndarray, fit: Sequence[FitParameter],
                    values: Sequence[float], roughness: float = 0.0):
    """Standard errors of the fitted parameters from the Jacobian at the optimum.

    Statistical part: ``cov_u = s^2 (J^T J)^-1`` with ``s^2 = sum r^2 / (m - n)`` (m
    residuals of non-zero weight, n parameters): the parameter changes that raise the
    objective by about ``s^2``. The law's response changes in small jumps with the
    parameters (buckling events), so the objective has a jitter ``roughness``
    (:meth:`Calibration.roughness`) within which the optimum cannot be located; the
    reported standard error includes it: ``cov_u = (s^2 + roughness) (J^T J)^-1``. Mapped
    to the parameters by ``dx/du``.

    A parameter is flagged ``not identifiable`` when its Jacobian column is zero, ``at
    bound`` when it is within 0.2 % of the range from a bound (its error is then not
    meaningful), ``weakly
    identifiable`` when its standard error exceeds a quarter of its value or a tenth of
    its bound range.

    Returns:
        ``(std_errors, statistical std_errors, status per parameter, warnings)``.
    """
    m, n = jac.shape
    s2 = residual_variance(r, jac)
    jtj = jac.T @ jac
    status, warns = [], []
    inv = np.linalg.pinv(jtj, rcond=1e-12)
    sing = np.linalg.svd(jac, compute_uv=False) if m and n else np.zeros(n)
    cond = float(sing[0] / sing[-1]) if len(sing) and sing[-1] > 0 else math.inf
    se, se_stat = np.empty(n), np.empty(n)
    for j, (p, x) in enumerate(zip(fit, values, strict=True)):
        d = abs(p.dx_du(x))
        se_stat[j] = d * math.sqrt(max(s2 * inv[j, j], 0.0))
        se[j] = d * math.sqrt(max((s2 + roughness) * inv[j, j], 0.0))
        col = float(np.linalg.norm(jac[:, j]))
        u = p.to_unit(x)
        if col == 0.0 or not math.isfinite(se[j]):
            status.append("not identifiable")
            warns.append(f"{p.name} is not identifiable: the objective does not change with it "
                         "at the optimum (zero Jacobian column)")
        elif u <= 2e-3 or u >= 1.0 - 2e-3:  # within 0.2 % of the range
            status.append("at bound")
            warns.append(f"{p.name} = {x:.6g} is at a bound ({p.lower:g}:{p.upper:g}): its "
                         "standard error is not meaningful; widen --bounds if allowed")
        elif se[j] > 0.25 * abs(x) or se[j] > 0.1 * abs(p.upper - p.lower):
            status.append("weakly identifiable")
            warns.append(f"{p.name} is weakly identifiable: standard error {se[j]:.3g} against "
                         f"the value {x:.6g}")
        else:
            status.append("ok")
    if cond > 1e8 and n > 1:
        warns.append(f"the Jacobian at the optimum is ill-conditioned (condition number "
                     f"{cond:.3g}): some combination of the parameters is not identifiable")
    return se, se_stat, status, warns
