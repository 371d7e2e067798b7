"""Calibrate the 3D-H parameters against laboratory tests: ``h3d-calibrate``.

The law's response depends on ``kn / r_g`` (a stress), ``kt / kn``, ``phi_g`` and the
initial void ratio (H3D-NOTES §4; Xiong, Nicot & Yin 2017, eqs. 1, 16-20). This module
fits any subset of the parameters to a set of laboratory tests by weighted least
squares, running the material-point drivers (:mod:`h3d_fenicsx.point.drivers`) for every
test and parameter vector, in parallel.

What is compared (all in the laboratory convention, compression positive):

* **drained** triaxial: q and the volumetric strain eps_v against the axial strain;
* **undrained** triaxial: q and p against the axial strain;
* **oedometric** and **isotropic** compression: eps_v (equivalently e) against p.

The model and the laboratory are put on the same footing as follows.

* **Void ratio.** The laboratory ``e0`` is the void ratio at the start of shearing,
  after consolidation. The model starts stress-free at its own ``e0`` (eq. 20 fixes
  alpha0) and is compressed isotropically to the test's ``p0``; its ``e0`` is found by a
  scalar root find (:func:`model_e0`: secant steps, bracketed by
  :func:`scipy.optimize.brentq` if they stall) so that the void ratio *after* that
  compression equals the laboratory one to 1e-10. A laboratory ``e0`` whose model preimage lies
  outside the domain of eq. (20), [0.40509, 1.08946], is an input error at the starting
  parameters; during the fit such a trial is run from the end of the domain and flagged.
* **Strain measure.** The kernel integrates increments applied to the current
  geometry: its strains are logarithmic, ``eps = sum(d eps)``, ``e = (1 + e0) exp(-eps_v)
  - 1``. Laboratory strains are engineering strains (``dH/H0``, ``dV/V0``; the kfs files
  compute e from eps_v in that way), so the model's strains are converted,
  ``eps_eng = 1 - exp(-eps_log)``, before the comparison (``--strain-measure log`` if the
  data are logarithmic). At 20 % axial strain the two measures differ by 2.3 % strain.
* **Readings.** Only readings on the monotonic loading envelope of the loading variable
  (eps_a, or p for compression tests) enter: a reading counts only when it exceeds every
  earlier one, so unload-reload loops, pauses and repeated readings drop out
  (:func:`h3d_fenicsx.point.labdata.monotonic_envelope`). Each reading inside
  ``--eps-range`` is weighted by the share of the strain range it stands for (trapezoid
  rule), so uneven spacing does not weight densely read parts more, and every test's
  weights sum to one. With ``--at-strains 1,2,5,10,15,20`` the triaxial tests enter
  instead by their envelope interpolated at those axial strains (percent; those inside
  the range and the readings), with equal weights: the points at which the report gives
  the errors.
* **Normalisation.** Per test, q (and p, undrained) residuals are divided by the
  test's peak q inside the range, eps_v residuals by ``max(max |eps_v|, ev_floor)``
  (``ev_floor`` = 2 % by default), so that loose and dense tests and all pressures count
  alike; ``--weights q=1,ev=1`` weights the two kinds. After the peak of a test that
  softens (q at the end of the range more than 5 % below its peak: a dense test) eps_v is
  weighted by ``--post-peak-ev-weight`` (0.25): the measured volume change of a
  localised specimen is not that of a homogeneous element.
* **Objective.** ``F = (1/N_tests) sum_tests sum_readings w_i r_i^2``, i.e. the mean
  over the tests of the weighted mean square of the normalised residuals (sqrt(F) is an
  RMS error, a fraction of the peak for q).

The optimiser is :func:`scipy.optimize.least_squares` (trust-region reflective, with
bounds) in unit-scaled variables ``u`` in [0, 1] (log10 for the stiffnesses), with a
central-difference Jacobian at steps of 1 % of the range, all of whose runs are made in
one parallel batch: the law's response changes in small jumps with the parameters
(buckling events moving between load steps), so the objective has a jitter that much
smaller steps would mistake for slopes. ``--global`` runs
:func:`scipy.optimize.differential_evolution` (fixed seed) first and starts the local
fit from its best point. The standard errors come from the Jacobian at the optimum and
include that jitter (:func:`standard_errors`).

Model runs use the axisymmetric fast path (``axisym:`` sets,
:class:`~h3d_fenicsx.point.drivers.DriverOptions` ``axisymmetric=True``, loading along x1;
default ``axisym:48x48+sym``, axial increments of 2e-4 up to 2 % and 1e-3 beyond, chosen
by ``demos/calibrate_kfs.py --study``: q within about 3 % of the peak (RMS) of the
default set at 1e-4 increments, eps_v within 0.13 %) in worker processes with one Numba
thread each; every run is deterministic and the residuals are assembled in a fixed order,
so the result does not depend on ``--jobs``.
At the optimum the tests are run again with the package's default orientation set
(``default`` = ``turned:40x40x40+sym``, general path, along x1) and the difference is
reported.

Outputs (``--out``): ``fitted.toml`` (a full parameter file, loadable by ``--params``),
``report.md``, ``report.csv``, ``objective.csv`` (the history), one PNG per test.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import math
import os
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from h3d_fenicsx.law import parameters as h3d_parameters
from h3d_fenicsx.law.parameters import E0_MAX, E0_MIN, H3DParameters
from h3d_fenicsx.point import labdata
from h3d_fenicsx.point.labdata import LabDataError, LabTest

#: Orientation set of the fit (fast path, loading axisymmetric about x1); chosen by the
#: study in ``demos/report/calibration/README.md`` (section 2).
FIT_ORIENTATIONS = "axisym:48x48+sym"
#: Axial strain increments of the fit's model runs (logarithmic strain), same study:
#: FIT_D_EPS_START up to FIT_EPS_START (the stiff start and the peak of loose tests),
#: FIT_D_EPS beyond.
FIT_D_EPS = 1e-3
FIT_D_EPS_START = 2e-4
FIT_EPS_START = 0.02
#: Stress increments of the isotropic compression to p0.
N_ISO = 20
#: The check at the optimum: the package's default set, general path, along x1.
CHECK_ORIENTATIONS = "default"
#: Strains (engineering, fractions) at which the report gives the errors.
REPORT_STRAINS = (0.01, 0.02, 0.05, 0.10, 0.15, 0.20)

#: Parameters that can be fitted (TOML names, plus kn_over_r_g with r_g fixed).
FITTABLE = ("kn_over_r_g", "kn", "r_g", "kt_over_kn", "kt", "phi_g", "renewal_strain",
            "renewal_load")
#: Fitted on a log10 scale (stiffnesses, lengths, the renewal strain: positive, wide ranges).
LOG_SCALE = ("kn_over_r_g", "kn", "r_g", "kt", "renewal_strain")
#: Parameters that act only with a renewal (``renewal = "turnover"`` in the start set).
RENEWAL_ONLY = ("renewal_strain", "renewal_load")
#: Default bounds (inside the validated ranges of H3DParameters; kn, kt/kn are open-ended
#: there). kn/r_g: 1e7-1e10 Pa puts p0/(kn/r_g), which sets where the peak and the end of
#: the contraction are (demos/report/README.md §1), between 1e-5 and 4e-2 for 100-400 kPa.
DEFAULT_BOUNDS = {
    "kn_over_r_g": (1e7, 1e10),
    "kt_over_kn": (0.05, 1.5),
    "phi_g": (10.0, 50.0),
    "renewal_strain": (0.005, 0.2),
    "renewal_load": (0.0, 1.0),
}
#: Pairs that cannot be fitted together (the response depends on kn/r_g and kt/kn only).
_CONFLICTS = (("kn", "kn_over_r_g"), ("r_g", "kn_over_r_g"), ("kn", "r_g"), ("kt", "kt_over_kn"))
_NOT_FITTABLE = {
    "e0": "it is set per test from the laboratory void ratio (root find)",
    "alpha0": "it is derived from e0 (eq. 20)",
    "substeps": "it is an integer option, not a material parameter",
    "orientations": "it is an option, not a material parameter",
    "localisation": "it is an option, not a material parameter",
    "buckling": "it is an option, not a material parameter",
    "renewal": "it is an option (set it in the --params file), not a material parameter",
}


class CalibrationError(ValueError):
    """Bad input to the calibration (the command line exits with status 2)."""


# --------------------------------------------------------------------------------------
# Fitted parameters: names, bounds, scaling
# --------------------------------------------------------------------------------------


def default_bounds(name: str, base: H3DParameters) -> tuple[float, float]:
    """Default bounds of a fittable parameter (documented in :data:`DEFAULT_BOUNDS`)."""
    if name in DEFAULT_BOUNDS:
        return DEFAULT_BOUNDS[name]
    lo, hi = DEFAULT_BOUNDS["kn_over_r_g"]
    if name == "kn":
        return lo * base.r_g, hi * base.r_g
    if name == "r_g":
        return base.kn / hi, base.kn / lo
    if name == "kt":
        a, b = DEFAULT_BOUNDS["kt_over_kn"]
        return a * base.kn, b * base.kn
    raise CalibrationError(f"no default bounds for {name!r}")


def parameter_value(params: H3DParameters, name: str) -> float:
    """Value of a fittable parameter in a parameter set."""
    return params.kn_over_r_g if name == "kn_over_r_g" else float(getattr(params, name))


def apply_values(base: H3DParameters, names: Sequence[str], values: Sequence[float],
                 **extra) -> H3DParameters:
    """``base`` with the fitted parameters set (``kn_over_r_g`` sets kn at fixed r_g)."""
    kw = dict(extra)
    for n, v in zip(names, values, strict=True):
        v = float(v)
        if n == "kn_over_r_g":
            kw["kn"] = v * base.r_g
        else:
            kw[n] = v
    return base.with_overrides(**kw)


@dataclasses.dataclass(frozen=True)
class FitParameter:
    """One fitted parameter with its bounds and the scaling of the optimiser's variable.

    The optimiser works on ``u`` in [0, 1]: ``u = (T(x) - T(lo)) / (T(hi) - T(lo))`` with
    ``T = log10`` for :data:`LOG_SCALE` parameters, the identity otherwise.
    """

    name: str
    lower: float
    upper: float
    start: float

    @property
    def log(self) -> bool:
        return self.name in LOG_SCALE

    def _t(self, x):
        return np.log10(x) if self.log else np.asarray(x, dtype=float)

    def to_unit(self, x: float) -> float:
        lo, hi = self._t(self.lower), self._t(self.upper)
        return float((self._t(x) - lo) / (hi - lo))

    def from_unit(self, u: float) -> float:
        lo, hi = self._t(self.lower), self._t(self.upper)
        t = lo + (hi - lo) * float(u)
        x = 10.0**t if self.log else t
        return float(min(max(x, self.lower), self.upper))

    def dx_du(self, x: float) -> float:
        """Derivative of the parameter with respect to the unit variable at ``x``."""
        lo, hi = self._t(self.lower), self._t(self.upper)
        return float((hi - lo) * (x * math.log(10.0) if self.log else 1.0))


def parse_fit(spec: str) -> list[str]:
    """``"kn_over_r_g,kt_over_kn,phi_g"`` -> the names, checked."""
    names = [s.strip() for s in str(spec).split(",") if s.strip()]
    if not names:
        raise CalibrationError("--fit is empty: name at least one parameter, e.g. "
                               "--fit kn_over_r_g,kt_over_kn,phi_g")
    for n in names:
        if n in _NOT_FITTABLE:
            raise CalibrationError(f"--fit {n}: {n} cannot be fitted: {_NOT_FITTABLE[n]}")
        if n not in FITTABLE:
            raise CalibrationError(f"--fit: unknown parameter {n!r}; fittable: "
                                   f"{', '.join(FITTABLE)}")
    if len(set(names)) != len(names):
        raise CalibrationError(f"--fit {spec!r}: a parameter is named twice")
    for a, b in _CONFLICTS:
        if a in names and b in names:
            raise CalibrationError(f"--fit: {a} and {b} cannot be fitted together (the response "
                                   "depends on kn/r_g and kt/kn only)")
    return names


def parse_bounds(items: Sequence[str] | None) -> dict[str, tuple[float, float]]:
    """``["phi_g=20:45", ...]`` -> ``{"phi_g": (20.0, 45.0)}`` (syntax only)."""
    out: dict[str, tuple[float, float]] = {}
    for item in items or []:
        for part in str(item).split(","):
            part = part.strip()
            if not part:
                continue
            try:
                name, rng = part.split("=", 1)
                lo_s, hi_s = rng.split(":", 1)
                lo, hi = float(lo_s), float(hi_s)
            except ValueError:
                raise CalibrationError(f"--bounds {part!r} is not understood: use NAME=LOW:HIGH, "
                                       "e.g. phi_g=20:45") from None
            name = name.strip()
            if not (math.isfinite(lo) and math.isfinite(hi)):
                raise CalibrationError(f"--bounds {part!r}: the bounds must be finite numbers")
            if not lo < hi:
                raise CalibrationError(f"--bounds {part!r}: the lower bound must be below the "
                                       "upper one")
            out[name] = (lo, hi)
    return out


def make_fit_parameters(names: Sequence[str], bounds: Mapping[str, tuple[float, float]],
                        base: H3DParameters) -> list[FitParameter]:
    """The fitted parameters with their bounds, checked against the validated ranges.

    Raises:
        CalibrationError: bounds for a parameter that is not fitted, a bound outside the
            validated range of :class:`H3DParameters`, a log-scaled bound <= 0, or a
            starting value outside the bounds.
    """
    inert = [n for n in names if n in RENEWAL_ONLY and base.renewal == "none"]
    if inert:
        raise CalibrationError(f"--fit {inert[0]}: it acts only with a renewal; set renewal = "
                               "\"turnover\" in the --params file")
    extra = sorted(set(bounds) - set(names))
    if extra:
        raise CalibrationError(f"--bounds {extra[0]}=...: {extra[0]} is not fitted (--fit "
                               f"{','.join(names)})")
    out = []
    for n in names:
        lo, hi = bounds.get(n, default_bounds(n, base))
        for which, v in (("lower", lo), ("upper", hi)):
            if n in LOG_SCALE and v <= 0.0:
                raise CalibrationError(f"--bounds {n}={lo:g}:{hi:g}: the {which} bound {v:g} is "
                                       f"outside the validated range ({n} > 0)")
            try:
                apply_values(base, [n], [v])
            except ValueError as exc:
                raise CalibrationError(f"--bounds {n}={lo:g}:{hi:g}: the {which} bound is outside "
                                       f"the validated range: {exc}") from None
        start = parameter_value(base, n)
        if not lo <= start <= hi:
            raise CalibrationError(f"the starting value {n} = {start:g} (from --params) is outside "
                                   f"its bounds {lo:g}:{hi:g}; change --bounds or --params")
        out.append(FitParameter(n, float(lo), float(hi), float(start)))
    return out


# --------------------------------------------------------------------------------------
# The objective's targets: the laboratory readings prepared for the comparison
# --------------------------------------------------------------------------------------


@dataclasses.dataclass
class ObjectiveOptions:
    """How readings are compared (see the module docstring).

    Attributes:
        eps_range: (low, high) of the axial strain (triaxial tests) of the readings used,
            fractions of the laboratory strain measure; for the compression tests the
            readings up to the largest p are used.
        w_q: Weight of the q residuals (drained, undrained).
        w_ev: Weight of the eps_v residuals (drained, compression tests).
        w_p: Weight of the p residuals (undrained).
        ev_floor: Smallest volumetric scale (fraction).
        post_peak_ev_weight: Factor on the eps_v weights after the peak of a softening test.
        peak_drop: A test softens if q at the end of the range is below
            ``(1 - peak_drop)`` times its peak.
        strain_measure: ``"engineering"`` (default) or ``"log"``: the laboratory strains.
        at_strains: None (every reading, trapezoid weights) or axial strains (fractions)
            at which triaxial tests are compared, equally weighted (``--at-strains``).
    """

    eps_range: tuple[float, float] = (0.0, 0.20)
    w_q: float = 1.0
    w_ev: float = 1.0
    w_p: float = 1.0
    ev_floor: float = 0.02
    post_peak_ev_weight: float = 0.25
    peak_drop: float = 0.05
    strain_measure: str = "engineering"
    at_strains: tuple[float, ...] | None = None

    def __post_init__(self):
        if self.at_strains is not None:
            xs = tuple(float(x) for x in self.at_strains)
            if not xs or any(not (math.isfinite(x) and 0.0 < x <= 0.6) for x in xs):
                raise CalibrationError(f"--at-strains {self.at_strains!r} is not allowed: give "
                                       "axial strains in (0, 60] %")
            object.__setattr__(self, "at_strains", tuple(sorted(set(xs))))
        lo, hi = self.eps_range
        if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 <= lo < hi <= 0.6):
            raise CalibrationError(f"--eps-range {lo:g}:{hi:g} is not allowed: need "
                                   "0 <= low < high <= 0.6 (fractions: 0:0.20 = 0 to 20 %)")
        for name in ("w_q", "w_ev", "w_p", "post_peak_ev_weight"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise CalibrationError(f"{name} = {v!r} is not allowed: it must be >= 0")
        if not (math.isfinite(self.ev_floor) and self.ev_floor > 0.0):
            raise CalibrationError(f"--ev-floor {self.ev_floor!r} is not allowed: it must be > 0")
        if not (0.0 < self.peak_drop < 1.0):
            raise CalibrationError(f"peak_drop = {self.peak_drop!r}: must be in (0, 1)")
        if self.strain_measure not in ("engineering", "log"):
            raise CalibrationError(f"--strain-measure {self.strain_measure!r}: use engineering "
                                   "or log")


@dataclasses.dataclass
class Target:
    """The readings of one test that enter the objective, with their weights.

    Attributes:
        test: The laboratory test.
        x: Loading variable of the kept readings (eps_a, or p for compression tests).
        weights: Trapezoid weights of the readings, summing to 1.
        values: Measured quantities at the readings, ``name -> array``.
        scales: Normalisation of each quantity.
        factors: Weight factor of each quantity per reading (kind weight x post-peak).
        softening: True if the test has a peak inside the range (a dense test).
        x_peak: Loading variable at the peak of q (triaxial tests).
        x_max: Largest loading variable of the kept readings.
        eps_hi: Upper end of the strain range (triaxial tests).
    """

    test: LabTest
    x: np.ndarray
    weights: np.ndarray
    values: dict[str, np.ndarray]
    scales: dict[str, float]
    factors: dict[str, np.ndarray]
    softening: bool
    x_peak: float
    x_max: float
    eps_hi: float = math.inf

    @property
    def n_residuals(self) -> int:
        return len(self.x) * len(self.values)


def _trapezoid_weights(x: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Share of [lo, hi] each reading stands for (half the gaps to its neighbours)."""
    if len(x) == 1:
        return np.ones(1)
    edges = np.concatenate([[lo], 0.5 * (x[1:] + x[:-1]), [hi]])
    edges = np.clip(edges, lo, hi)
    w = np.diff(edges)
    w = np.maximum(w, 0.0)
    s = w.sum()
    return w / s if s > 0.0 else np.full(len(x), 1.0 / len(x))


def prepare_target(test: LabTest, opts: ObjectiveOptions) -> Target:
    """Select, weight and normalise the readings of one test (module docstring).

    Raises:
        CalibrationError: no reading of the test inside the strain range.
    """
    kind = test.kind
    triaxial = kind in ("drained", "undrained")
    lo, hi = opts.eps_range
    xall = test.eps_a if triaxial else test.p
    env = labdata.monotonic_envelope(xall)
    if triaxial:
        env = env[(xall[env] >= lo) & (xall[env] <= hi)]
    else:
        env = env[xall[env] > test.p0 * (1.0 - 1e-9)] if len(env) else env
        if test.eps_a is not None and len(env):
            env = env[test.eps_a[env] <= hi]
    if len(env) < 2:
        where = f"inside --eps-range {lo:g}:{hi:g}" if triaxial else "on a loading path"
        raise CalibrationError(f"test {test.name} ({test.path}): no readings {where} (fewer than "
                               "two on the monotonic envelope)")
    x = xall[env]
    weights = _trapezoid_weights(x, float(x[0]) if not triaxial else lo,
                                 float(x[-1]) if not triaxial else min(hi, float(x[-1])))
    x_max = float(x[-1])
    if triaxial and opts.at_strains is not None:
        # the envelope at the chosen strains (inside the range and the readings)
        xs = np.array([s for s in opts.at_strains if lo <= s <= x_max * (1 + 1e-12)])
        if len(xs) == 0:
            raise CalibrationError(f"test {test.name} ({test.path}): none of --at-strains "
                                   f"{', '.join(f'{100 * s:g}' for s in opts.at_strains)} % "
                                   f"lies inside its readings (0-{100 * x_max:.3g} %)")
        env_x = x
        x, weights = xs, np.full(len(xs), 1.0 / len(xs))

        def at(values):
            return np.interp(xs, env_x, values)
    else:
        def at(values):
            return values
    n = len(x)
    values: dict[str, np.ndarray] = {}
    scales: dict[str, float] = {}
    factors: dict[str, np.ndarray] = {}
    softening, x_peak = False, math.nan
    if triaxial:
        q_env = test.q[env]
        k = int(np.argmax(q_env))
        q_peak = float(q_env[k])
        if not q_peak > 0.0:
            raise CalibrationError(f"test {test.name}: q never positive inside the strain range")
        x_peak = float(xall[env][k])
        q = at(q_env)
        softening = bool(q_env[-1] < (1.0 - opts.peak_drop) * q_peak)
        values["q"], scales["q"], factors["q"] = q, q_peak, np.full(n, opts.w_q)
        if kind == "drained":
            ev = test.eps_v[env]
            values["eps_v"] = at(ev)
            scales["eps_v"] = max(float(np.max(np.abs(ev))), opts.ev_floor)
            f = np.full(n, opts.w_ev)
            if softening:
                f[x > x_peak] *= opts.post_peak_ev_weight
            factors["eps_v"] = f
        else:
            values["p"], scales["p"], factors["p"] = at(test.p[env]), q_peak, np.full(n, opts.w_p)
    else:
        ev = test.eps_v[env]
        values["eps_v"] = ev
        scales["eps_v"] = max(float(np.max(np.abs(ev))), opts.ev_floor)
        factors["eps_v"] = np.full(n, opts.w_ev)
    return Target(test=test, x=x, weights=weights, values=values, scales=scales,
                  factors=factors, softening=softening, x_peak=x_peak, x_max=x_max,
                  eps_hi=hi)


# --------------------------------------------------------------------------------------
# Model runs (in worker processes)
# --------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """What one model run of a test needs (picklable, no arrays).

    Attributes:
        name: The test's name (for messages).
        kind: Test type.
        p0: Starting (confining) pressure, Pa.
        e_lab: Void ratio at the start of the test (after consolidation).
        eps_max: Final axial strain of the model run (its own logarithmic measure).
        p_max: Final pressure of the compression tests (Pa), else 0.
        d_eps: Axial strain increment (logarithmic) beyond ``eps_start``.
        d_eps_start: Axial strain increment up to ``eps_start``.
        eps_start: Axial strain of the first, finer part of the run (0: none).
        orientations: Orientation set of the run.
        axisymmetric: Use the axisymmetric fast path (``axisym:`` sets only).
        n_iso: Stress increments of the isotropic compression to p0.
    """

    name: str
    kind: str
    p0: float
    e_lab: float
    eps_max: float
    p_max: float
    d_eps: float
    d_eps_start: float
    eps_start: float
    orientations: str
    axisymmetric: bool
    n_iso: int = N_ISO


def _to_model_strain(eps: float, measure: str) -> float:
    return -math.log1p(-eps) if measure == "engineering" else eps


def run_spec(target: Target, opts: ObjectiveOptions, settings: FitSettings,
             orientations: str | None = None) -> RunSpec:
    """The model run that covers a test's readings.

    Triaxial runs go to the largest reading's axial strain (in the model's logarithmic
    measure), in increments ``d_eps_start`` up to ``eps_start`` and ``d_eps`` beyond (a
    whole number of each); compression tests to the largest p.
    """
    t = target.test
    oset = settings.orientations if orientations is None else orientations
    axi = oset.startswith("axisym")
    d_eps, d0, e_start = settings.d_eps, settings.d_eps_start, settings.eps_start
    if t.kind in ("drained", "undrained"):
        # to the end of the range if the readings go beyond it (the report's strains)
        lab_max = float(np.max(t.eps_a))
        e_model = _to_model_strain(min(max(target.x_max, lab_max), opts.eps_range[1]),
                                   opts.strain_measure)
        if e_start > 0.0 and e_model > e_start:
            eps_max = e_start + d_eps * math.ceil((e_model - e_start) / d_eps - 1e-9)
        else:
            e_start = 0.0
            eps_max = d_eps * math.ceil(e_model / d_eps - 1e-9)
        p_max = 0.0
    else:
        eps_max, p_max, e_start = 0.0, float(target.x_max), 0.0
    return RunSpec(t.name, t.kind, float(t.p0), float(t.e0), float(eps_max), p_max,
                   float(d_eps), float(d0), float(e_start), oset, axi, settings.n_iso)


def _worker_init() -> None:
    """Each worker process: one Numba thread (set before Numba is first imported)."""
    os.environ["NUMBA_NUM_THREADS"] = "1"
    try:
        import numba

        numba.set_num_threads(1)
    except Exception:  # pragma: no cover - numba missing is reported by the run itself
        pass


class _DomainError(Exception):
    pass


def model_e0(params: H3DParameters, spec: RunSpec, options=None):
    """The model's initial e0 whose void ratio after isotropic compression to p0 is e_lab.

    A scalar root find on ``g(e0) = e_after(e0) - e_lab`` in the domain of eq. (20),
    [E0_MIN, E0_MAX]: ``e_after`` is the model's void ratio after its isotropic
    compression to p0 (``n_iso`` stress increments), which grows with e0 with a slope
    close to 1 (the compression is small). Secant steps from ``e_lab`` (usually three
    compressions to 1e-10), bracketed by :func:`scipy.optimize.brentq` if they do not
    converge; deterministic (it depends on the inputs only).

    Returns:
        ``(e0_model, material, iso_results)``.

    Raises:
        _DomainError: the preimage lies outside the domain (the message names the test and
            the value).
    """
    from scipy.optimize import brentq

    from h3d_fenicsx.point.laboratory import isotropic_compression, make_h3d_material

    cache: dict[float, tuple] = {}

    def iso(e0):
        e0 = float(e0)
        if e0 not in cache:
            m = make_h3d_material(params.with_overrides(e0=e0))
            res = isotropic_compression(m, spec.p0, spec.n_iso, options=options)
            if "failed" in res.meta:
                raise RuntimeError(f"test {spec.name}: isotropic compression to {spec.p0:g} Pa "
                                   f"failed: {res.meta['failed']}")
            cache[e0] = (m, res)
        return cache[e0]

    def g(e0):
        return float(iso(e0)[1].e[-1]) - spec.e_lab

    def above():
        msg = (f"test {spec.name}: the laboratory e0 = {spec.e_lab:.4f} needs a model e0 above "
               f"{E0_MAX:.5f}, the upper end of the model's domain (eq. 20)")
        try:  # the largest void ratio the model reaches after compression to p0
            msg += (f": after compression to p0 = {spec.p0 / 1e3:g} kPa the model reaches at "
                    f"most e = {g(E0_MAX) + spec.e_lab:.4f}")
        except Exception:  # the hexagons at the end of the domain may not hold p0 at all
            pass
        return _DomainError(msg)

    if spec.e_lab > E0_MAX:
        raise above()
    x0 = max(spec.e_lab, E0_MIN)
    g0 = g(x0)
    if g0 > 0.0:
        raise _DomainError(f"test {spec.name}: the laboratory e0 = {spec.e_lab:.4f} needs a model "
                           f"e0 below {E0_MIN:.5f}, the lower end of the model's domain (eq. 20)")
    tol = 1e-10
    if abs(g0) <= tol:
        return (x0, *iso(x0))
    # secant steps (slope ~ 1), kept inside the domain
    xa, ga = x0, g0
    xb = min(x0 - g0, E0_MAX)
    for _ in range(6):
        gb = g(xb)
        if abs(gb) <= tol:
            return (xb, *iso(xb))
        if gb == ga:
            break
        xn = xb - gb * (xb - xa) / (gb - ga)
        if not (E0_MIN <= xn <= E0_MAX):
            break
        xa, ga, xb = xb, gb, xn
    # bracketed fallback
    lo, hi = x0, x0
    while True:
        hi = min(hi + max(2.0 * abs(g0), 1e-4), E0_MAX)
        if g(hi) >= 0.0:
            break
        if hi >= E0_MAX:
            raise above()
        lo = hi
    root = brentq(g, lo, hi, xtol=1e-12, rtol=4 * np.finfo(float).eps)
    return (root, *iso(root))


def simulate(spec: RunSpec, param_dict: dict) -> dict:
    """One model run of a test (worker function; never raises).

    Returns:
        A dict with ``eps_a``, ``q``, ``p``, ``eps_v``, ``e`` (arrays, the model's own
        logarithmic strains, counted from the start of the test), ``e0_model``,
        ``domain`` (None, or the message when the laboratory e0 had no preimage and the
        run started from the end of the domain), ``failed`` (None or the driver's
        reason), ``error`` (an exception message: nothing could be run), ``wall_s``.
    """
    t0 = time.perf_counter()
    try:
        from h3d_fenicsx import point as dr

        params = H3DParameters.from_dict(param_dict)
        params = params.with_overrides(orientations=spec.orientations)
        opt = dr.DriverOptions(axisymmetric=spec.axisymmetric, stop_on_failure=True)
        domain = None
        try:
            e0m, material, iso = model_e0(params, spec, opt)
        except _DomainError as exc:
            domain = str(exc)
            e0m = E0_MAX if "above" in domain else E0_MIN
            material = dr.make_h3d_material(params.with_overrides(e0=e0m))
            iso = dr.isotropic_compression(material, spec.p0, spec.n_iso, options=opt)
        failed = iso.meta.get("failed")
        if spec.kind in ("drained", "undrained"):
            fn = dr.drained_triaxial if spec.kind == "drained" else dr.undrained_triaxial
            kw = {"confining": spec.p0} if spec.kind == "drained" else {}
            legs = [(spec.eps_max, spec.d_eps)]
            if spec.eps_start > 0.0:
                legs = [(spec.eps_start, spec.d_eps_start),
                        (spec.eps_max - spec.eps_start, spec.d_eps)]
            parts, state, strain = [], iso.state, iso.end_strain
            for eps, d in legs:
                res = fn(material, state, eps, d, options=opt, strain=strain, **kw)
                parts.append(res)
                state, strain = res.state, res.end_strain
                failed = res.meta.get("failed")
                if failed:
                    break
            out = _join(parts)
        elif spec.kind == "isotropic":
            res = dr.isotropic_compression(material, spec.p_max, 50, state=iso.state,
                                           options=opt, strain=iso.end_strain)
            failed = res.meta.get("failed")
            out = dict(eps_a=res.eps_a, q=res.q, p=res.p, eps_v=res.eps_v, e=res.e)
        else:  # oedometric: chunks of 1 % until p_max is passed (at most 40 %)
            parts, state, strain = [], iso.state, iso.end_strain
            for _ in range(40):
                res = dr.oedometric_compression(material, state, 0.01, spec.d_eps, options=opt,
                                                strain=strain)
                parts.append(res)
                state, strain = res.state, res.end_strain
                failed = res.meta.get("failed")
                if failed or res.p[-1] >= spec.p_max:
                    break
            out = _join(parts)
        out = {k: np.asarray(v, dtype=np.float64) for k, v in out.items()}
        out.update(e0_model=float(e0m), domain=domain, failed=failed, error=None,
                   wall_s=time.perf_counter() - t0)
        return out
    except Exception as exc:  # a trial point that cannot be run at all
        return dict(error=f"{type(exc).__name__}: {exc}", failed=None, domain=None,
                    e0_model=math.nan, wall_s=time.perf_counter() - t0)


def _join(parts) -> dict[str, np.ndarray]:
    """Records of consecutive runs as one (strains continued from the previous end)."""
    out = {}
    for k in ("eps_a", "q", "p", "eps_v", "e"):
        arrs, off = [], 0.0
        for i, r in enumerate(parts):
            v = np.asarray(getattr(r, k), dtype=np.float64)
            if k in ("eps_a", "eps_v"):
                v = v + off
                off = float(v[-1])
            arrs.append(v if i == 0 else v[1:])
        out[k] = np.concatenate(arrs)
    return out


def _simulate_task(task):
    return simulate(*task)


class ModelRunner:
    """Runs :func:`simulate` tasks in order, in worker processes (``jobs > 1``) or here.

    Worker processes are started with the ``spawn`` method and one Numba thread each
    (:func:`_worker_init`). Results come back in the order of the tasks.
    """

    def __init__(self, jobs: int = 1):
        if not (isinstance(jobs, int) and jobs >= 1):
            raise CalibrationError(f"--jobs {jobs!r} is not allowed: it must be an integer >= 1")
        self.jobs = jobs
        self._pool: ProcessPoolExecutor | None = None

    def __enter__(self) -> ModelRunner:
        if self.jobs > 1:
            self._pool = ProcessPoolExecutor(max_workers=self.jobs, mp_context=get_context("spawn"),
                                             initializer=_worker_init)
        return self

    def __exit__(self, *exc) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def map(self, tasks: Sequence[tuple[RunSpec, dict]]) -> list[dict]:
        if self._pool is None:
            return [simulate(*t) for t in tasks]
        return list(self._pool.map(_simulate_task, tasks, chunksize=1))


# --------------------------------------------------------------------------------------
# Comparison of a model run with a test
# --------------------------------------------------------------------------------------


def model_curve(run: dict, measure: str) -> dict[str, np.ndarray] | None:
    """A model run in the laboratory strain measure (None if nothing was run)."""
    if run.get("error") is not None or "eps_a" not in run:
        return None
    conv = (lambda v: -np.expm1(-v)) if measure == "engineering" else (lambda v: v)
    return {"eps_a": conv(run["eps_a"]), "eps_v": conv(run["eps_v"]), "q": run["q"],
            "p": run["p"], "e": run["e"]}


def model_at(curve: dict[str, np.ndarray] | None, kind: str, x: np.ndarray,
             name: str) -> np.ndarray:
    """A model quantity at the loading variable ``x`` of the readings.

    Beyond the end of a run that stopped early (the point lost its load-carrying
    meso-structures) q and p are taken as zero and eps_v as its last value; a run that
    could not be made at all gives q = p = 0, eps_v = 0.
    """
    x = np.asarray(x, dtype=float)
    if curve is None:
        return np.zeros_like(x)
    xm = curve["eps_a"] if kind in ("drained", "undrained") else curve["p"]
    y = curve[name]
    if len(xm) < 2:
        return np.full_like(x, y[-1] if name == "eps_v" else 0.0)
    if kind not in ("drained", "undrained"):  # p need not be monotonic: use its envelope
        keep = labdata.monotonic_envelope(xm)
        xm, y = xm[keep], y[keep]
    out = np.interp(x, xm, y)
    beyond = x > xm[-1] * (1.0 + 1e-12) + 1e-15
    if np.any(beyond):
        out[beyond] = y[-1] if name == "eps_v" else 0.0
    return out


def residuals(target: Target, curve: dict | None) -> np.ndarray:
    """Weighted, normalised residuals of one test (order: quantity, then reading)."""
    parts = []
    for name, meas in target.values.items():
        mod = model_at(curve, target.test.kind, target.x, name)
        w = np.sqrt(target.weights * target.factors[name])
        parts.append(w * (mod - meas) / target.scales[name])
    return np.concatenate(parts)


def _lab_at(test: LabTest, name: str, x: float) -> float:
    xs = test.eps_a if test.kind in ("drained", "undrained") else test.p
    env = labdata.monotonic_envelope(xs)
    xe, ye = xs[env], getattr(test, name)[env]
    if not (xe[0] <= x <= xe[-1]):
        return math.nan
    return float(np.interp(x, xe, ye))


def test_errors(target: Target, curve: dict | None,
                strains: Sequence[float] = REPORT_STRAINS) -> dict[str, float]:
    """Errors reported per test.

    Triaxial tests: ``err_q_<s>`` = |q_model - q_lab| / peak q at eps_a = s (NaN outside
    the readings or the range), ``err_ev_<s>`` = |eps_v,model - eps_v,lab| (absolute,
    fraction), ``err_p_<s>`` (undrained, fraction of the peak q); their means over the
    strains; ``rms_<quantity>`` the weighted RMS of the normalised residual over all
    readings; ``objective`` the test's share ``sum w r^2``.
    """
    t = target.test
    out: dict[str, float] = {}
    triaxial = t.kind in ("drained", "undrained")
    r = residuals(target, curve)
    out["objective"] = float(np.sum(r * r))
    k = 0
    for name in target.values:
        n = len(target.x)
        seg = r[k:k + n]
        fac = target.factors[name]
        wsum = float(np.sum(target.weights * fac))
        out[f"rms_{name}"] = float(math.sqrt(np.sum(seg * seg) / wsum)) if wsum > 0 else math.nan
        k += n
    if not triaxial:
        return out
    lo, hi = 0.0, min(target.eps_hi, float(np.max(t.eps_a)))
    q_peak = target.scales["q"]
    for name, key, scale in (("q", "q", q_peak), ("eps_v", "ev", 1.0), ("p", "p", q_peak)):
        if name not in target.values:
            continue
        errs = []
        for s in strains:
            lab = _lab_at(t, name, s) if lo <= s <= hi + 1e-9 else math.nan
            if math.isfinite(lab):
                mod = float(model_at(curve, t.kind, np.array([s]), name)[0])
                err = abs(mod - lab) / scale
            else:
                err = math.nan
            out[f"err_{key}_{_pct(s)}"] = err
            errs.append(err)
        fin = [e for e in errs if math.isfinite(e)]
        out[f"mean_err_{key}"] = float(np.mean(fin)) if fin else math.nan
    return out


def _pct(s: float) -> str:
    return f"{100 * s:g}"


# --------------------------------------------------------------------------------------
# The calibration
# --------------------------------------------------------------------------------------


@dataclasses.dataclass
class FitSettings:
    """Numerical settings of a calibration (command-line defaults)."""

    orientations: str = FIT_ORIENTATIONS
    d_eps: float = FIT_D_EPS
    d_eps_start: float = FIT_D_EPS_START
    eps_start: float = FIT_EPS_START
    n_iso: int = N_ISO
    diff_step: float = 0.01
    jacobian: str = "central"
    ftol: float = 5e-3
    xtol: float = 1e-3
    max_evals: int = 40
    global_stage: bool = False
    de_popsize: int = 5
    de_maxiter: int = 6
    seed: int = 12345
    check: bool = True
    check_tests: int | None = None
    check_orientations: str = CHECK_ORIENTATIONS
    jobs: int = 1

    def __post_init__(self):
        from h3d_fenicsx.law.orientations import check_orientation_name

        try:
            check_orientation_name(self.orientations)
            check_orientation_name(self.check_orientations)
        except ValueError as exc:
            raise CalibrationError(f"--orientations: {exc}") from None
        for flag, v in (("--d-eps", self.d_eps), ("--d-eps-start", self.d_eps_start)):
            if not (math.isfinite(v) and 0.0 < v <= 0.01):
                raise CalibrationError(f"{flag} {v!r} is not allowed: it must be in (0, 0.01]")
        if not (math.isfinite(self.eps_start) and 0.0 <= self.eps_start < 0.5):
            raise CalibrationError(f"--eps-start {self.eps_start!r} is not allowed: it must be in "
                                   "[0, 0.5)")
        if self.eps_start > 0.0:
            n = self.eps_start / self.d_eps_start
            if abs(n - round(n)) > 1e-9 * max(n, 1.0):
                raise CalibrationError(f"--eps-start {self.eps_start:g} is not a whole number of "
                                       f"--d-eps-start {self.d_eps_start:g}")
        if self.jacobian not in ("central", "forward"):
            raise CalibrationError(f"--jacobian {self.jacobian!r}: use central or forward")
        if not (0.0 < self.diff_step < 0.5):
            raise CalibrationError(f"--diff-step {self.diff_step!r}: must be in (0, 0.5)")
        for name in ("max_evals", "de_popsize", "de_maxiter", "n_iso"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 1):
                raise CalibrationError(f"{name} = {v!r} is not allowed: it must be an integer >= 1")
        if self.check_tests is not None and not (isinstance(self.check_tests, int)
                                                 and self.check_tests >= 0):
            raise CalibrationError(f"--check-tests {self.check_tests!r}: must be an integer >= 0")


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


# --------------------------------------------------------------------------------------
# Outputs
# --------------------------------------------------------------------------------------


def check_out_dir(path) -> Path:
    """Create the output folder and check that it is writable (CalibrationError if not)."""
    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".h3d-calibrate-write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise CalibrationError(f"--out {str(path)!r} is not writable: "
                               f"{exc.strerror or exc}") from None
    return out


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(float(v))
    return '"' + str(v).replace("\\", "\\\\").replace('"', '\\"') + '"'


def write_fitted_toml(result: CalibrationResult, path) -> Path:
    """A full parameter file (as ``h3d_fenicsx/data/default.toml``), loadable by --params."""
    p = result.fitted
    lines = [
        "# 3D-H parameters fitted by h3d-calibrate (h3d_fenicsx.point.calibrate).",
        f"# Tests: {', '.join(t.name for t in result.tests)}",
        f"# Fitted: {', '.join(f.name for f in result.fit)}; objective {result.objective:.6g} "
        f"(start {result.start_objective:.6g}).",
        f"# Fit made with orientations = {result.settings.orientations!r} (fast path, along x1), "
        f"d_eps = {result.settings.d_eps:g}; the file keeps the starting set's orientations.",
        "# e0 is that of the starting parameters: each test's model e0 follows from its",
        "# laboratory void ratio after isotropic compression to p0 (see report.csv).",
        "",
    ]
    d = p.to_dict()
    comments = {
        "kn": f"normal contact stiffness (N/m); kn/r_g = {p.kn_over_r_g:.6g} Pa",
        "kt_over_kn": "kt / kn",
        "phi_g": "inter-granular friction angle (deg)",
        "e0": "initial void ratio (eq. 20 -> alpha0)",
        "r_g": "grain radius (m)",
    }
    comments.update(renewal="renewal of meso-structures (issue 11)",
                    renewal_strain="gamma_t: deviatoric strain of a meso-structure's life",
                    renewal_load="chi: load of a reborn meso-structure / mean overlap")
    for key in ("kn", "kt_over_kn", "phi_g", "e0", "r_g", "orientations", "substeps",
                "localisation", "buckling", "renewal", "renewal_strain", "renewal_load"):
        if key not in d:
            continue  # the renewal keys, without a renewal
        v = d[key]
        c = comments.get(key)
        lines.append(f"{key} = {_toml_value(v)}" + (f"   # {c}" if c else ""))
    lines.append("")
    lines.append("# Model e0 per test (laboratory e at the start of shearing -> model e0):")
    for t, run in zip(result.tests, result.runs, strict=True):
        lines.append(f"#   {t.name}: p0 = {t.p0 / 1e3:.2f} kPa, e_lab = {t.e0:.4f} -> "
                     f"e0_model = {run.get('e0_model', math.nan):.5f}")
    path = Path(path)
    path.write_text("\n".join(lines) + "\n")
    H3DParameters.from_toml(path)  # it must load
    return path


def _fmt(v, digits=4) -> str:
    if v is None:
        return ""
    if isinstance(v, str):
        return v
    if isinstance(v, int | np.integer):
        return str(int(v))
    v = float(v)
    if not math.isfinite(v):
        return ""
    return f"{v:.{digits}g}"


def _pc(v, digits=2) -> str:
    """A fraction as a percentage for the markdown report."""
    return "" if v is None or not math.isfinite(float(v)) else f"{100 * float(v):.{digits}f}"


def overall_numbers(result: CalibrationResult, errors: Sequence[dict | None] | None = None):
    """Means over the tests of the per-test errors (triaxial tests)."""
    errors = result.errors if errors is None else errors
    keys: list[str] = []
    for e in errors:
        if e:
            keys.extend(k for k in e if k not in keys)
    out = {}
    for k in keys:
        vals = [e[k] for e in errors if e and k in e and math.isfinite(e[k])]
        out[k] = float(np.mean(vals)) if vals else math.nan
        if k.startswith("mean_err") and vals:
            out["max_" + k] = float(np.max(vals))
    return out


def write_report_csv(result: CalibrationResult, path) -> Path:
    """``report.csv``: one row per test, the overall row, then one row per parameter.

    Column ``row`` tells which: ``test``, ``overall`` (means over the tests, ``max_*`` the
    worst test), ``parameter``, ``fit``. Errors are fractions (q and p of the test's peak q,
    eps_v absolute).
    """
    strains = [_pct(s) for s in REPORT_STRAINS]
    err_cols = ([f"err_q_{s}" for s in strains] + ["mean_err_q"]
                + [f"err_ev_{s}" for s in strains] + ["mean_err_ev"]
                + [f"err_p_{s}" for s in strains] + ["mean_err_p"])
    cols = (["row", "name", "type", "p0_kPa", "e0_lab", "e0_model", "peak_q_kPa", "softening"]
            + err_cols + ["rms_q", "rms_eps_v", "rms_p", "objective"]
            + [f"check_{c}" for c in ("mean_err_q", "mean_err_ev", "objective")]
            + ["value", "start", "lower", "upper", "std_error", "std_error_statistical",
               "status"])
    rows = []
    for i, (t, tg, run, e) in enumerate(zip(result.tests, result.targets, result.runs,
                                            result.errors, strict=True)):
        row = {"row": "test", "name": t.name, "type": t.kind, "p0_kPa": t.p0 / 1e3,
               "e0_lab": t.e0, "e0_model": run.get("e0_model"),
               "peak_q_kPa": tg.scales.get("q", math.nan) / 1e3, "softening": int(tg.softening)}
        row.update({k: e.get(k) for k in err_cols + ["rms_q", "rms_eps_v", "rms_p"]})
        row["objective"] = e["objective"]
        ce = result.check_errors[i] if result.check_errors else None
        if ce:
            for c in ("mean_err_q", "mean_err_ev", "objective"):
                row[f"check_{c}"] = ce.get(c)
        rows.append(row)
    ov = overall_numbers(result)
    row = {"row": "overall", "name": "mean", "objective": result.objective}
    row.update({k: ov.get(k) for k in err_cols + ["rms_q", "rms_eps_v", "rms_p"]})
    if result.check_errors:
        co = overall_numbers(result, result.check_errors)
        row["check_mean_err_q"] = co.get("mean_err_q")
        row["check_mean_err_ev"] = co.get("mean_err_ev")
        row["check_objective"] = result.check_objective
    rows.append(row)
    rows.append({"row": "overall", "name": "max", "mean_err_q": ov.get("max_mean_err_q"),
                 "mean_err_ev": ov.get("max_mean_err_ev"), "mean_err_p": ov.get("max_mean_err_p")})
    for p, v, se, ss, st in zip(result.fit, result.values, result.std_errors,
                                result.std_errors_stat, result.identifiable, strict=True):
        rows.append({"row": "parameter", "name": p.name, "value": v, "start": p.start,
                     "lower": p.lower, "upper": p.upper, "std_error": se,
                     "std_error_statistical": ss, "status": st})
    rows.append({"row": "fit", "name": "objective", "value": result.objective,
                 "start": result.start_objective})
    rows.append({"row": "fit", "name": "roughness", "value": result.roughness})
    rows.append({"row": "fit", "name": "residual_variance", "value": result.s2})
    rows.append({"row": "fit", "name": "evaluations", "value": result.n_evaluations})
    if result.check_errors:
        rows.append({"row": "fit", "name": "check_objective", "value": result.check_objective,
                     "start": result.timings.get("check_fast_objective")})
    path = Path(path)
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for r in rows:
            w.writerow([_fmt(r.get(c), 10) for c in cols])
    return path


def write_history(result: CalibrationResult, path) -> Path:
    """``objective.csv``: every evaluated parameter vector, in order."""
    path = Path(path)
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["evaluation", "stage", "objective", "best"] + [p.name for p in result.fit]
                   + ["wall_s"])
        for h in result.history:
            w.writerow([h.evaluation, h.stage, f"{h.objective:.10g}", f"{h.best:.10g}"]
                       + [f"{v:.10g}" for v in h.values] + [f"{h.wall_s:.2f}"])
    return path


def write_report_md(result: CalibrationResult, path, command: str | None = None) -> Path:
    """``report.md``: the parameters, the objective, the per-test table, the check."""
    st, op = result.settings, result.options
    L = ["# h3d-calibrate report", ""]
    if command:
        L += ["Command:", "", "```", command, "```", ""]
    steps = (f"{st.d_eps_start:g} up to {100 * st.eps_start:g} % axial strain, then {st.d_eps:g}"
             if st.eps_start > 0 else f"{st.d_eps:g}")
    L += [f"Tests: {len(result.tests)} ({', '.join(t.name for t in result.tests)}). "
          f"Readings used: eps_a in [{_pc(op.eps_range[0], 0)}, {_pc(op.eps_range[1], 0)}] % "
          f"({op.strain_measure} strains), monotonic envelope only. Model: orientation set "
          f"`{st.orientations}` (loading along x1), axial increments {steps} (logarithmic "
          f"strain), isotropic compression to p0 in {st.n_iso} steps, the model e0 of each test "
          "set so that its void ratio after that compression equals the laboratory e0.", "",
          f"Objective F (mean over tests of the weighted mean square of the normalised "
          f"residuals; weights q {op.w_q:g}, eps_v {op.w_ev:g}, p {op.w_p:g}; eps_v scale "
          f"max(max|eps_v|, {op.ev_floor:g}); eps_v after the peak of softening tests x "
          f"{op.post_peak_ev_weight:g}): start **{result.start_objective:.5f}**, final "
          f"**{result.objective:.5f}** (sqrt {math.sqrt(result.objective):.4f}). "
          f"{result.n_evaluations} evaluations of all tests; optimiser: {result.message}", "",
          "## Parameters", "",
          "| parameter | start | fitted | lower | upper | standard error | (statistical part) "
          "| status |", "|---|---|---|---|---|---|---|---|"]
    for p, v, se, ss, s in zip(result.fit, result.values, result.std_errors,
                               result.std_errors_stat, result.identifiable, strict=True):
        L.append(f"| {p.name} | {p.start:.6g} | **{v:.6g}** | {p.lower:g} | {p.upper:g} | "
                 f"{se:.3g} | {ss:.3g} | {s} |")
    fp = result.fitted
    L += ["", f"Full set (`fitted.toml`): kn = {fp.kn:.6g} N/m, r_g = {fp.r_g:g} m "
          f"(kn/r_g = {fp.kn_over_r_g:.6g} Pa), kt/kn = {fp.kt_over_kn:.6g}, phi_g = "
          f"{fp.phi_g:.6g} deg, localisation {fp.localisation}, buckling {fp.buckling}.",
          "", f"Standard errors: from the Jacobian J at the optimum ({st.jacobian} differences, "
          f"step {st.diff_step:g} of the unit-scaled range), (s^2 + R) (J^T J)^-1, with s^2 = "
          "sum r^2 / (m - n) the residual variance (the statistical part, which assumes "
          "independent residuals) and R the roughness of the objective (its jitter from "
          "buckling events moving between load steps as the parameters change, measured at "
          f"steps of a tenth of that): here s^2 = {result.s2:.3g}, R = {result.roughness:.3g}.",
          ""]
    if result.warnings:
        L += ["Warnings:", ""] + [f"- {w}" for w in result.warnings] + [""]
    # per-test table
    strains = [_pct(s) for s in REPORT_STRAINS]
    L += ["## Per test", "",
          "Error of q at the axial strains below as a percentage of the test's peak q, of "
          "eps_v in absolute percent; `mean` over those strains; `rms` over all readings "
          "(weighted, normalised as in the objective).", "",
          "| test | p0 kPa | e0 lab | e0 model | " + " | ".join(f"q {s} %" for s in strains)
          + " | mean q | " + " | ".join(f"ev {s} %" for s in strains) + " | mean ev | F_i |",
          "|" + "---|" * (4 + 2 * len(strains) + 3)]
    for t, run, e in zip(result.tests, result.runs, result.errors, strict=True):
        if t.kind not in ("drained", "undrained"):
            L.append(f"| {t.name} ({t.kind}) | {t.p0 / 1e3:.0f} | {t.e0:.3f} | "
                     f"{run.get('e0_model', math.nan):.4f} | " + " | ".join("" for _ in strains)
                     + f" | | {' | '.join('' for _ in strains)} | | {e['objective']:.5f} |")
            continue
        L.append(f"| {t.name} | {t.p0 / 1e3:.0f} | {t.e0:.3f} | {run.get('e0_model', math.nan):.4f}"
                 " | " + " | ".join(_pc(e.get(f"err_q_{s}"), 1) for s in strains)
                 + f" | **{_pc(e.get('mean_err_q'), 1)}** | "
                 + " | ".join(_pc(e.get(f"err_ev_{s}"), 2) for s in strains)
                 + f" | **{_pc(e.get('mean_err_ev'), 2)}** | {e['objective']:.5f} |")
    ov = overall_numbers(result)
    L += ["| **mean** | | | | " + " | ".join(_pc(ov.get(f"err_q_{s}"), 1) for s in strains)
          + f" | **{_pc(ov.get('mean_err_q'), 1)}** | "
          + " | ".join(_pc(ov.get(f"err_ev_{s}"), 2) for s in strains)
          + f" | **{_pc(ov.get('mean_err_ev'), 2)}** | {result.objective:.5f} |", ""]
    L += [f"Overall: mean error of q {_pc(ov.get('mean_err_q'), 1)} % of the peak (worst test "
          f"{_pc(ov.get('max_mean_err_q'), 1)} %), of eps_v {_pc(ov.get('mean_err_ev'), 2)} % "
          f"(worst {_pc(ov.get('max_mean_err_ev'), 2)} %); RMS over the curves: q "
          f"{_pc(ov.get('rms_q'), 1)} % of the peak"
          + (f", eps_v {_pc(ov.get('rms_eps_v'), 1)} % of its scale." if math.isfinite(
              ov.get("rms_eps_v", math.nan)) else " (eps_v not weighted)."), ""]
    s_ = ov.get("mean_err_q")
    st0 = overall_numbers(result, result.start_errors)
    L += [f"At the starting parameters: mean error of q {_pc(st0.get('mean_err_q'), 1)} %, of "
          f"eps_v {_pc(st0.get('mean_err_ev'), 2)} %." if s_ is not None else "", ""]
    # check
    if result.check_errors and any(result.check_errors):
        fast_obj = result.timings.get("check_fast_objective", math.nan)
        L += ["## Check with the default orientation set", "",
              f"The tests re-run at the fitted parameters with `{st.check_orientations}` "
              "(general path, loading along x1, same increments): objective of these tests "
              f"{result.check_objective:.5f} against {fast_obj:.5f} with the fit's set.", "",
              "| test | mean q fit set | mean q default set | mean ev fit set | mean ev default "
              "set | max abs diff of q (% of peak) |", "|---|---|---|---|---|---|"]
        for i, (t, ce) in enumerate(zip(result.tests, result.check_errors, strict=True)):
            if not ce:
                continue
            e = result.errors[i]
            diff = _curve_difference(result, i)
            L.append(f"| {t.name} | {_pc(e.get('mean_err_q'), 1)} | {_pc(ce.get('mean_err_q'), 1)}"
                     f" | {_pc(e.get('mean_err_ev'), 2)} | {_pc(ce.get('mean_err_ev'), 2)} | "
                     f"{_pc(diff, 2)} |")
        L.append("")
    tm = result.timings
    L += ["## Time", "", ", ".join(f"{k.removesuffix('_s')} {v:.0f} s" for k, v in tm.items()
                                   if k.endswith("_s")) + f" (wall, {st.jobs} job(s)); the model "
          f"runs took {tm.get('model_runs_cpu', math.nan):.0f} s in all (the sum of their own "
          f"wall times; {result.n_evaluations} evaluations of {len(result.tests)} tests, the "
          "check not included).", ""]
    L += ["## Figures", ""] + [f"![{t.name}]({t.name}.png)" for t in result.tests] + [""]
    path = Path(path)
    path.write_text("\n".join(L))
    return path


def _curve_difference(result: CalibrationResult, i: int) -> float:
    """Largest |q_fit-set - q_default-set| over the test's readings / the test's peak."""
    run = result.check_runs[i] if result.check_runs else None
    if run is None:
        return math.nan
    tg = result.targets[i]
    if "q" not in tg.values:
        return math.nan
    c0 = result.curves[i]
    c1 = model_curve(run, result.options.strain_measure)
    a = model_at(c0, tg.test.kind, tg.x, "q")
    b = model_at(c1, tg.test.kind, tg.x, "q")
    return float(np.max(np.abs(a - b)) / tg.scales["q"])


def plot_test(result: CalibrationResult, i: int, path) -> Path:
    """One PNG per test: lab (points) and model (line): q, eps_v and q/p against eps_a
    (compression tests: eps_v and e against p)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t, tg, c = result.tests[i], result.targets[i], result.curves[i]
    chk = result.check_runs[i] if result.check_runs else None
    cc = model_curve(chk, result.options.strain_measure) if chk else None
    fig, ax = plt.subplots(1, 3, figsize=(14, 4.2))
    lab_kw = dict(marker="o", ms=2.5, ls="none", color="0.35", label="laboratory")
    used_kw = dict(marker="o", ms=2.5, ls="none", color="tab:blue", label="used in the fit")
    mod_kw = dict(color="tab:red", lw=1.6, label=f"model ({result.settings.orientations})")
    chk_kw = dict(color="tab:green", lw=1.0, ls="--",
                  label=f"model ({result.settings.check_orientations})")
    if t.kind in ("drained", "undrained"):
        ea = 100 * t.eps_a
        ax[0].plot(ea, t.q / 1e3, **lab_kw)
        ax[0].plot(100 * tg.x, tg.values["q"] / 1e3, **used_kw)
        second = "eps_v" if t.kind == "drained" else "p"
        lab2 = 100 * t.eps_v if second == "eps_v" else t.p / 1e3
        ax[1].plot(ea, lab2, **lab_kw)
        with np.errstate(divide="ignore", invalid="ignore"):
            ax[2].plot(ea, t.q / t.p, **lab_kw) if t.p is not None else None
        for cur, kw in ((c, mod_kw), (cc, chk_kw)):
            if cur is None:
                continue
            ax[0].plot(100 * cur["eps_a"], cur["q"] / 1e3, **kw)
            y2 = 100 * cur["eps_v"] if second == "eps_v" else cur["p"] / 1e3
            ax[1].plot(100 * cur["eps_a"], y2, **kw)
            with np.errstate(divide="ignore", invalid="ignore"):
                ax[2].plot(100 * cur["eps_a"], cur["q"] / cur["p"], **kw)
        ax[0].set(xlabel="axial strain (%)", ylabel="q (kPa)")
        if second == "eps_v":
            ax[1].set(xlabel="axial strain (%)", ylabel="volumetric strain (%) [contraction +]")
            ax[1].invert_yaxis()
        else:
            ax[1].set(xlabel="axial strain (%)", ylabel="p (kPa)")
        ax[2].set(xlabel="axial strain (%)", ylabel="q/p")
        for a in ax:
            a.axvspan(100 * result.options.eps_range[1], max(100 * t.eps_a.max(), 1e-9),
                      color="0.9", zorder=0)
    else:
        ax[0].semilogx(t.p / 1e3, 100 * t.eps_v, **lab_kw)
        ax[1].semilogx(t.p / 1e3, t.e, **lab_kw)
        for cur, kw in ((c, mod_kw), (cc, chk_kw)):
            if cur is None:
                continue
            ax[0].semilogx(cur["p"] / 1e3, 100 * cur["eps_v"], **kw)
            ax[1].semilogx(cur["p"] / 1e3, t.e0 - (1 + t.e0) * cur["eps_v"], **kw)
        ax[0].set(xlabel="p (kPa)", ylabel="volumetric strain (%)")
        ax[1].set(xlabel="p (kPa)", ylabel="void ratio e")
        ax[2].axis("off")
    for a in ax:
        a.grid(True, alpha=0.3)
    ax[0].legend(fontsize=7)
    e = result.errors[i]
    fig.suptitle(f"{t.name}: {t.kind}, p0 = {t.p0 / 1e3:.0f} kPa, e0 = {t.e0:.3f}; mean error q "
                 f"{_pc(e.get('mean_err_q'), 1)} % of peak, eps_v {_pc(e.get('mean_err_ev'), 2)} %",
                 fontsize=10)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def write_outputs(result: CalibrationResult, out, command: str | None = None,
                  plots: bool = True) -> list[Path]:
    """Write every output file into ``out``; return the paths."""
    out = check_out_dir(out)
    paths = [write_fitted_toml(result, out / "fitted.toml"),
             write_report_csv(result, out / "report.csv"),
             write_history(result, out / "objective.csv"),
             write_report_md(result, out / "report.md", command)]
    if plots:
        for i, t in enumerate(result.tests):
            paths.append(plot_test(result, i, out / f"{t.name}.png"))
    return paths


# --------------------------------------------------------------------------------------
# Command line
# --------------------------------------------------------------------------------------


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error message (exit status 2)."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message}\n")


def _range(spec: str) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in spec.split(":"))
    except ValueError:
        raise CalibrationError(f"--eps-range {spec!r} is not understood: use LOW:HIGH in "
                               "fractions, e.g. 0:0.20") from None
    return lo, hi


def _strains(spec: str | None) -> tuple[float, ...] | None:
    """``"1,2,5"`` (percent) -> (0.01, 0.02, 0.05)."""
    if spec is None:
        return None
    try:
        return tuple(float(x) / 100.0 for x in spec.split(",") if x.strip())
    except ValueError:
        raise CalibrationError(f"--at-strains {spec!r} is not understood: give percentages "
                               "separated by commas, e.g. 1,2,5,10,15,20") from None


def _weights(spec: str | None) -> dict[str, float]:
    out = {}
    for part in (spec or "").split(","):
        if not part.strip():
            continue
        try:
            k, v = part.split("=", 1)
            k = k.strip()
            if k not in ("q", "ev", "p"):
                raise ValueError
            out[k] = float(v)
        except ValueError:
            raise CalibrationError(f"--weights {part!r} is not understood: use q=W,ev=W,p=W") \
                from None
    return out


def build_parser() -> argparse.ArgumentParser:
    """The parser of ``h3d-calibrate`` / ``python -m h3d_fenicsx.point.calibrate``."""
    p = _Parser(
        prog="h3d-calibrate",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Fit 3D-H parameters to laboratory tests (weighted least squares of q and "
                    "eps_v against eps_a for drained, q and p for undrained triaxial tests, eps_v "
                    "against p for oedometric and isotropic compression).",
        epilog="Strains are fractions after unit conversion (--eps-range 0:0.20 = 0 to 20 %% "
               "axial strain); stresses in the file's unit (--units), --p0 in kPa. A .toml "
               "TEST_FILE is a manifest: [[test]] tables with file, type, format, columns, "
               "units, p0_kPa, e0, name. Bad input exits with status 2.")
    p.add_argument("tests", nargs="+", metavar="TEST_FILE",
                   help="laboratory test files (kfs or csv) or TOML manifests")
    p.add_argument("--fit", required=True,
                   help=f"comma-separated parameters to fit, of {', '.join(FITTABLE)}")
    p.add_argument("--params", metavar="START.toml", default=None,
                   help="starting and fixed parameters (default: the shipped set)")
    p.add_argument("--bounds", action="append", default=[], metavar="NAME=LOW:HIGH",
                   help="bounds of a fitted parameter (repeatable); defaults: kn_over_r_g "
                        "1e7:1e10 Pa, kt_over_kn 0.05:1.5, phi_g 10:50 deg, kn and kt from those")
    p.add_argument("--eps-range", default="0:0.20", metavar="LOW:HIGH",
                   help="axial-strain range of the readings used, as fractions of the converted "
                        "strain (0:0.20 = 0 to 20 %%; default 0:0.20)")
    p.add_argument("--format", choices=labdata.FORMATS, default=None,
                   help="file format (default: csv for .csv files, else kfs)")
    p.add_argument("--columns", default=None, metavar="Q=COL,...",
                   help="csv: quantity=column (1-based number or header name) for eps_a, eps_v, "
                        "q, p, e, e.g. eps_a=1,eps_v=2,q=6")
    p.add_argument("--units", default=None, metavar="STRAIN,STRESS",
                   help="units of the file: strain percent|permille|fraction, stress Pa|kPa|MPa "
                        "(default percent,kPa)")
    p.add_argument("--type", action="append", default=None, choices=labdata.TEST_TYPES,
                   help="test type: once for all files or once per file (default drained)")
    p.add_argument("--p0", action="append", type=float, default=None, metavar="KPA",
                   help="starting pressure in kPa for files without a p column (once, or once per "
                        "file)")
    p.add_argument("--e0", action="append", type=float, default=None,
                   help="void ratio at the start of the test for files without a void-ratio "
                        "column (once, or once per file)")
    p.add_argument("--strain-measure", choices=("engineering", "log"), default="engineering",
                   help="strain measure of the laboratory data (default engineering: dH/H0, "
                        "dV/V0); the model's logarithmic strains are converted to it")
    p.add_argument("--weights", default=None, metavar="q=1,ev=1,p=1",
                   help="weights of the q, eps_v and p residuals (default 1 each)")
    p.add_argument("--ev-floor", type=float, default=0.02,
                   help="smallest volumetric scale of the eps_v residuals (fraction, default 0.02)")
    p.add_argument("--post-peak-ev-weight", type=float, default=0.25,
                   help="factor on the eps_v weights after the peak of softening (dense) tests, "
                        "whose measured eps_v is affected by localisation (default 0.25)")
    p.add_argument("--at-strains", default=None, metavar="PCT,...",
                   help="compare triaxial tests only at these axial strains (percent, e.g. "
                        "1,2,5,10,15,20: the report's), equally weighted, instead of at every "
                        "reading")
    p.add_argument("--global", dest="global_stage", action="store_true",
                   help="differential evolution (fixed seed) before the local fit")
    p.add_argument("--jobs", type=int, default=len(os.sched_getaffinity(0)),
                   help="worker processes (default: the cores available, "
                        f"{len(os.sched_getaffinity(0))} here)")
    p.add_argument("--orientations", default=FIT_ORIENTATIONS,
                   help=f"orientation set of the fit (default {FIT_ORIENTATIONS}: the "
                        "axisymmetric fast path)")
    p.add_argument("--d-eps", type=float, default=FIT_D_EPS,
                   help=f"axial strain increment of the model runs beyond --eps-start "
                        f"(logarithmic; default {FIT_D_EPS:g})")
    p.add_argument("--d-eps-start", type=float, default=FIT_D_EPS_START,
                   help=f"axial strain increment up to --eps-start (default {FIT_D_EPS_START:g})")
    p.add_argument("--eps-start", type=float, default=FIT_EPS_START,
                   help=f"axial strain of the finer first part of the model runs (default "
                        f"{FIT_EPS_START:g}; 0: uniform --d-eps)")
    p.add_argument("--diff-step", type=float, default=0.01,
                   help="finite-difference step of the Jacobian in the unit-scaled variables "
                        "(default 0.01 of the bound range, log10 for stiffnesses)")
    p.add_argument("--jacobian", choices=("central", "forward"), default="central",
                   help="finite differences of the Jacobian (default central: 2 runs of every "
                        "test per parameter, accurate at the large steps the jitter needs)")
    p.add_argument("--max-evals", type=int, default=40,
                   help="largest number of objective evaluations of the local fit (default 40)")
    p.add_argument("--ftol", type=float, default=5e-3,
                   help="least_squares ftol: stop when an iteration lowers the objective by less "
                        "than this fraction (default 5e-3; the objective's jitter makes smaller "
                        "changes meaningless)")
    p.add_argument("--xtol", type=float, default=1e-3, help="least_squares xtol (default 1e-3)")
    p.add_argument("--de-popsize", type=int, default=5,
                   help="global stage: population per parameter (default 5)")
    p.add_argument("--de-maxiter", type=int, default=6,
                   help="global stage: generations after the first (default 6)")
    p.add_argument("--seed", type=int, default=12345, help="global stage seed (default 12345)")
    p.add_argument("--no-check", action="store_true",
                   help="skip the re-run at the optimum with the default orientation set")
    p.add_argument("--check-tests", type=int, default=None, metavar="N",
                   help="re-run only N tests (spread over the list) in the check (default all)")
    p.add_argument("--no-plots", action="store_true", help="do not write the PNG figures")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    return p


def _per_file(values, n: int, name: str):
    if values is None:
        return [None] * n
    if len(values) == 1:
        return list(values) * n
    if len(values) != n:
        raise CalibrationError(f"--{name} is given {len(values)} times for {n} test files: give it "
                               "once (for all) or once per file")
    return list(values)


def load_tests(args: argparse.Namespace) -> list[LabTest]:
    """The laboratory tests named on the command line (files and manifests)."""
    files = list(args.tests)
    types = _per_file(args.type, len(files), "type")
    p0s = _per_file(args.p0, len(files), "p0")
    e0s = _per_file(args.e0, len(files), "e0")
    tests: list[LabTest] = []
    for f, kind, p0, e0 in zip(files, types, p0s, e0s, strict=True):
        if f.lower().endswith(".toml"):
            defaults = {"format": args.format, "columns": args.columns, "units": args.units,
                        "type": kind or "drained", "p0_kPa": p0, "e0": e0}
            tests.extend(labdata.read_manifest(f, {k: v for k, v in defaults.items()
                                                   if v is not None}))
        else:
            tests.append(labdata.read_test(f, fmt=args.format, kind=kind or "drained",
                                           columns=args.columns, units=args.units,
                                           p0=None if p0 is None else 1e3 * p0, e0=e0))
    # equal names (files of the same stem in different folders): number them, for the figures
    total = {n: sum(t.name == n for t in tests) for n in {t.name for t in tests}}
    seen: dict[str, int] = {}
    for t in tests:
        if total[t.name] > 1:
            base = t.name
            seen[base] = seen.get(base, 0) + 1
            t.name = f"{base}-{seen[base]}"
    return tests


def setup_from_args(args: argparse.Namespace, log=print) -> Calibration:
    """Check every input and build the :class:`Calibration` (CalibrationError if bad)."""
    names = parse_fit(args.fit)
    bounds = parse_bounds(args.bounds)
    try:
        base = (H3DParameters.from_toml(args.params) if args.params
                else h3d_parameters.default_parameters())
    except (ValueError, OSError) as exc:
        raise CalibrationError(f"--params: {exc}") from None
    fit = make_fit_parameters(names, bounds, base)
    w = _weights(args.weights)
    options = ObjectiveOptions(eps_range=_range(args.eps_range), w_q=w.get("q", 1.0),
                               w_ev=w.get("ev", 1.0), w_p=w.get("p", 1.0),
                               ev_floor=args.ev_floor, post_peak_ev_weight=args.post_peak_ev_weight,
                               strain_measure=args.strain_measure,
                               at_strains=_strains(args.at_strains))
    settings = FitSettings(orientations=args.orientations, d_eps=args.d_eps,
                           d_eps_start=args.d_eps_start, eps_start=args.eps_start,
                           diff_step=args.diff_step, jacobian=args.jacobian, ftol=args.ftol,
                           xtol=args.xtol,
                           max_evals=args.max_evals, global_stage=args.global_stage,
                           de_popsize=args.de_popsize, de_maxiter=args.de_maxiter, seed=args.seed,
                           check=not args.no_check, check_tests=args.check_tests, jobs=args.jobs)
    for name in ("ftol", "xtol"):
        v = getattr(args, name)
        if not (math.isfinite(v) and v > 0.0):
            raise CalibrationError(f"--{name} {v!r} is not allowed: it must be > 0")
    check_out_dir(args.out)
    if not args.no_plots:
        try:
            import matplotlib  # noqa: F401
        except ImportError:
            raise CalibrationError("the figures need matplotlib, which does not import here: "
                                   "install it or pass --no-plots") from None
    tests = load_tests(args)
    return Calibration(tests, fit, base, options, settings, log=log)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``h3d-calibrate``; exit status 0, 2 on bad input, 1 on a failure."""
    parser = build_parser()
    args = parser.parse_args(argv)
    log = (lambda s: None) if args.quiet else (lambda s: print(s, flush=True))
    import importlib.util

    if importlib.util.find_spec("scipy") is None:
        print("h3d-calibrate: error: scipy is not installed; the fit needs scipy.optimize "
              "(pip install scipy)", file=sys.stderr)
        return 2
    try:
        cal = setup_from_args(args, log)
        log(f"h3d-calibrate: {len(cal.tests)} test(s), fitting {', '.join(p.name for p in cal.fit)}"
            f" with {cal.settings.orientations} at d_eps {cal.settings.d_eps:g}, "
            f"{cal.settings.jobs} job(s)")
        result = cal.run()
        command = "h3d-calibrate " + " ".join(sys.argv[1:] if argv is None else argv)
        paths = write_outputs(result, args.out, command, plots=not args.no_plots)
    except (CalibrationError, LabDataError) as exc:
        print(f"h3d-calibrate: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("h3d-calibrate: interrupted", file=sys.stderr)
        return 130
    ov = overall_numbers(result)
    log(f"objective {result.start_objective:.5f} -> {result.objective:.5f}; mean error of q "
        f"{_pc(ov.get('mean_err_q'), 1)} % of the peak, of eps_v {_pc(ov.get('mean_err_ev'), 2)} %")
    for p, v, se, s in zip(result.fit, result.values, result.std_errors, result.identifiable,
                           strict=True):
        log(f"  {p.name} = {v:.6g} +- {se:.3g} ({s})")
    for w in result.warnings:
        log(f"warning: {w}")
    log(f"wrote {len(paths)} files in {args.out} ({result.timings['total_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    # The imported module's main (not this __main__ copy): its classes are the package's,
    # and the worker processes find its functions by their module name.
    from h3d_fenicsx.point import calibrate as _calibrate

    sys.exit(_calibrate.main())
