"""Comparison of a model run with a laboratory test: residuals and reported errors.

The model's logarithmic strains are converted to the laboratory measure
(:func:`model_curve`) and the model is read at the readings' loading variable
(:func:`model_at`): the weighted, normalised residuals of the objective
(:func:`residuals`) and the per-test errors of the report at :data:`REPORT_STRAINS`
(:func:`test_errors`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from h3d_fenicsx.point import labdata
from h3d_fenicsx.point.calibrate.targets import Target
from h3d_fenicsx.point.labdata import LabTest

#: Strains (engineering, fractions) at which the report gives the errors.
REPORT_STRAINS = (0.01, 0.02, 0.05, 0.10, 0.15, 0.20)


def model_curve(run: dict, measure: str) -> dict[str, np.ndarray] | None:
    """A model run in the laboratory strain measure (None if nothing was run)."""
    if run.get("error") is not None or "eps_a" not in run:
        return None
    conv = (lambda v: -np.expm1(-v)) if measure == "engineering" else (lambda v: v)
    out = {"eps_a": conv(run["eps_a"]), "eps_v": conv(run["eps_v"]), "q": run["q"],
           "p": run["p"], "e": run["e"]}
    for k in ("sigma_v", "branch"):  # oedometric runs
        if k in run:
            out[k] = run[k]
    return out


def _oedometer_at(curve: dict[str, np.ndarray] | None, x: np.ndarray,
                  branch: np.ndarray) -> np.ndarray:
    """The model's void ratio at the vertical stresses ``x`` on the branches ``branch``
    (linear in the model's steps; beyond a branch the model ends at, or on a branch it
    did not reach, its last void ratio)."""
    from h3d_fenicsx.point.oedometer import branch_curve

    out = np.empty(len(x))
    if curve is None or "sigma_v" not in curve or len(curve["e"]) == 0:
        return np.full(len(x), 1e3)  # nothing run: a large miss
    sv, e, b = curve["sigma_v"], curve["e"], np.rint(curve["branch"]).astype(np.int64)
    for k in np.unique(branch):
        m = branch == k
        xs, ys = branch_curve(sv, e, b, int(k))
        if len(xs) < 2:
            out[m] = e[-1]
            continue
        order = np.argsort(xs, kind="stable")
        out[m] = np.interp(x[m], xs[order], ys[order])
        if k == b[-1]:  # the run ended on this branch: beyond its last step, its last e
            reached = (x[m] > xs[-1]) if xs[-1] >= xs[0] else (x[m] < xs[-1])
            out[np.flatnonzero(m)[reached]] = ys[-1]
    return out


def model_at(curve: dict[str, np.ndarray] | None, kind: str, x: np.ndarray,
             name: str, branch: np.ndarray | None = None) -> np.ndarray:
    """A model quantity at the loading variable ``x`` of the readings (oedometric tests:
    the void ratio at the vertical stress ``x`` on the branch ``branch``).

    Beyond the end of a run that stopped early (the point lost its load-carrying
    meso-structures) q and p are taken as zero and eps_v as its last value; a run that
    could not be made at all gives q = p = 0, eps_v = 0.
    """
    x = np.asarray(x, dtype=float)
    if kind == "oedometric":
        return _oedometer_at(curve, x, np.asarray(branch))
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
        mod = model_at(curve, target.test.kind, target.x, name, target.branch)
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
    if t.kind == "oedometric":
        out.update(_oedometer_errors(target, curve))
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


def _oedometer_errors(target: Target, curve: dict | None) -> dict[str, float]:
    """The oedometer's measures, model and laboratory, 25 -> 400 kPa: ``de_load_*`` the fall
    of e on first loading, ``recovered_*`` the fraction of it recovered on unloading
    (:func:`h3d_fenicsx.point.oedometer.branch_changes`), ``de_load_ratio`` model / lab."""
    from h3d_fenicsx.point.oedometer import branch_changes

    t = target.test
    low, high = t.p0 / 1e3, 400.0
    lab = branch_changes(t.sigma_v / 1e3, t.e, t.branch, low, high)
    mod = ((math.nan,) * 3 if curve is None or "sigma_v" not in curve else
           branch_changes(curve["sigma_v"] / 1e3, curve["e"], np.rint(curve["branch"]),
                          low, high))
    return {"de_load_lab": lab[0], "de_load_model": mod[0], "de_load_ratio": mod[0] / lab[0],
            "recovered_lab": lab[2], "recovered_model": mod[2]}


def _pct(s: float) -> str:
    return f"{100 * s:g}"
