"""The objective's targets: the laboratory readings prepared for the comparison.

Per test, the readings on the monotonic loading envelope inside the strain range (or the
envelope at ``--at-strains``), their trapezoid weights, the normalisation of each quantity
(the peak q, the volumetric scale) and the weight factors (kinds, eps_v after the peak of
a softening test): :class:`ObjectiveOptions`, :func:`prepare_target`. The package
docstring (:mod:`h3d_fenicsx.point.calibrate`) says why.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from h3d_fenicsx.point import labdata
from h3d_fenicsx.point.calibrate.settings import CalibrationError
from h3d_fenicsx.point.labdata import LabTest


@dataclasses.dataclass
class ObjectiveOptions:
    """How readings are compared (see the package docstring, :mod:`h3d_fenicsx.point.calibrate`).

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
        branch: Branch of each kept reading (oedometric tests), else None.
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
    branch: np.ndarray | None = None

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
    """Select, weight and normalise the readings of one test (the package docstring).

    Raises:
        CalibrationError: no reading of the test inside the strain range.
    """
    kind = test.kind
    if kind == "oedometric":
        return _oedometric_target(test, opts)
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


def _oedometric_target(test: LabTest, opts: ObjectiveOptions) -> Target:
    """The readings of an oedometric test: e at the readings' sigma_v on every branch, from
    the start (25 kPa) on; per branch trapezoid weights in ln sigma_v, each branch by its
    share of the whole ln sigma_v range; e normalised by the loading fall of e from the
    start to the largest sigma_v (so 1 = a miss by the whole measured compression)."""
    from h3d_fenicsx.point.oedometer import branch_curve

    sv, b = test.sigma_v, test.branch
    keep = np.flatnonzero(sv >= test.p0 * (1.0 - 1e-9))
    if len(keep) < 2:
        raise CalibrationError(f"test {test.name} ({test.path}): fewer than two readings at "
                               f"sigma_v >= {test.p0 / 1e3:g} kPa")
    weights = np.zeros(len(keep))
    for k in np.unique(b[keep]):
        m = b[keep] == k
        x = np.log(sv[keep][m])
        xs, _ = branch_curve(sv, sv, b, int(k))
        ends = np.log(np.clip([xs.min(), xs.max()], test.p0, None))
        lo_, hi_ = float(min(ends)), float(max(ends))
        order = np.argsort(x, kind="stable")
        w = np.zeros(len(x))
        w[order] = _trapezoid_weights(x[order], lo_, hi_) * (hi_ - lo_)
        weights[m] = w
    if not weights.sum() > 0.0:
        weights[:] = 1.0
    weights /= weights.sum()
    e = test.e[keep]
    x_max = float(np.max(sv[keep]))
    e_top = float(np.min(test.e[b == 1]))
    scale = max(test.e0 - e_top, 1e-4)
    return Target(test=test, x=sv[keep], weights=weights, values={"e": e},
                  scales={"e": scale}, factors={"e": np.full(len(keep), opts.w_ev)},
                  softening=False, x_peak=math.nan, x_max=x_max, branch=b[keep])
