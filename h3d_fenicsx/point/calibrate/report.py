"""The outputs of a calibration (``--out``).

``fitted.toml`` (a full parameter file, loadable by ``--params``), ``report.md``,
``report.csv``, ``objective.csv`` (the history of the objective) and one PNG per test:
:func:`write_outputs`.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from h3d_fenicsx.law.parameters import H3DParameters
from h3d_fenicsx.point.calibrate.compare import REPORT_STRAINS, _pct, model_at, model_curve
from h3d_fenicsx.point.calibrate.fit import CalibrationResult
from h3d_fenicsx.point.calibrate.settings import CalibrationError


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
    comments.update(renewal="renewal of meso-structures (none: the published law; turnover)",
                    renewal_strain="gamma_t: deviatoric strain of a meso-structure's life",
                    renewal_load="chi: load of a reborn meso-structure / mean overlap",
                    volumetric="volumetric mechanism (none; rearrangement, with turnover)",
                    rearrangement_strain="gamma_v: compression of a chain's rearrangement / "
                    "elastic strain",
                    critical_state_slope="lambda_r: newcomers' void ratio change per unit "
                    "ln(force level)")
    for key in ("kn", "kt_over_kn", "phi_g", "e0", "r_g", "orientations", "substeps",
                "localisation", "buckling", "renewal", "renewal_strain", "renewal_load",
                "volumetric", "rearrangement_strain", "critical_state_slope"):
        if key not in d:
            continue  # the renewal and volumetric keys, without them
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
    if H3DParameters.from_toml(path) != p:  # it must load, as the fitted set
        raise RuntimeError(f"{path}: the written parameter file does not give the fitted set")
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
    oedometric: list[str] = []
    for t, run, e in zip(result.tests, result.runs, result.errors, strict=True):
        if t.kind == "oedometric":
            oedometric.append(f"| {t.name} | {t.e0:.4f} | {run.get('e0_model', math.nan):.4f} | "
                              f"{e['de_load_lab']:.4f} | {e['de_load_model']:.4f} | "
                              f"{e['de_load_ratio']:.2f} | {e['recovered_lab']:.2f} | "
                              f"{e['recovered_model']:.2f} | {e['objective']:.5f} |")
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
    if oedometric:
        L += ["Oedometric tests (by the vertical stress, from 25 kPa): the fall of e from 25 "
              "to 400 kPa on first loading, laboratory and model, their ratio, and the "
              "fraction of it recovered on unloading to 25 kPa.", "",
              "| test | e lab (25 kPa) | e0 model | de lab | de model | model/lab | recovered "
              "lab | recovered model | F_i |", "|" + "---|" * 9, *oedometric, ""]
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
    elif t.kind == "oedometric":
        _plot_oedometric(ax, t, tg, ((c, mod_kw), (cc, chk_kw)), lab_kw, used_kw)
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
    if t.kind == "oedometric":
        what = (f"sigma_v from {t.p0 / 1e3:.0f} kPa, e there {t.e0:.4f}; fall of e to 400 kPa "
                f"model/lab {e['de_load_ratio']:.2f}, recovered on unloading model "
                f"{e['recovered_model']:.2f}, lab {e['recovered_lab']:.2f}")
    else:
        what = (f"p0 = {t.p0 / 1e3:.0f} kPa, e0 = {t.e0:.3f}; mean error q "
                f"{_pc(e.get('mean_err_q'), 1)} % of peak, eps_v {_pc(e.get('mean_err_ev'), 2)} %")
    fig.suptitle(f"{t.name}: {t.kind}, {what}", fontsize=10)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _plot_oedometric(ax, t, tg, curves, lab_kw, used_kw) -> None:
    """An oedometric test: e against sigma_v (log axis), eps_a against sigma_v."""
    ax[0].semilogx(t.sigma_v / 1e3, t.e, **lab_kw)
    ax[0].semilogx(tg.x / 1e3, tg.values["e"], **used_kw)
    ax[1].plot(t.sigma_v / 1e3, 100 * t.eps_a, **lab_kw)
    for cur, kw in curves:
        if cur is None or "sigma_v" not in cur:
            continue
        keep = cur["branch"] > 0
        ax[0].semilogx(cur["sigma_v"][keep] / 1e3, cur["e"][keep], **kw)
        ax[1].plot(cur["sigma_v"] / 1e3, 100 * cur["eps_a"], **kw)
    ax[0].set(xlabel="vertical stress sigma_v (kPa)", ylabel="void ratio e")
    ax[1].set(xlabel="vertical stress sigma_v (kPa)",
              ylabel="axial strain (%) [model: from its unloaded state]")
    ax[1].invert_yaxis()
    ax[2].axis("off")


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
