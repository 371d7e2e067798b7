"""The critical state of the 3D-H law with renewal, measured at the material point.

Run it from the project folder::

    python demos/critical_state.py            # about 3 minutes on 2 cores
    python demos/critical_state.py --help     # options (parameter file, set, folder)

What it does, from top to bottom:

1. loads the parameter file (default: the shipped Karlsruhe fine sand set with the
   ``turnover`` renewal, ``h3d_fenicsx/data/karlsruhe-fine-sand-turnover.toml``) and the published
   law's own fit to the same sand (``demos/report/calibration/fitted.toml``); the
   laboratory files are read from ``../shared/data/karlsruhe-fine-sand`` (``--data``;
   ``--no-lab`` skips that part where the data are not at hand, e.g. in the image);
2. runs the criteria tests at the material point: drained triaxial compression to
   40 % axial strain from p0 = 50, 100, 200, 400 kPa and e0 = 0.70, 0.85, 1.00 (void
   ratio at the start of shearing, after the isotropic compression), and undrained tests
   from e0 = 0.80, 0.90 at 100 and 300 kPa;
3. measures the criteria (stationarity over 30-40 %, one critical state per pressure, the
   e-ln p line, loose / dense behaviour, the features of H3D-NOTES §5) and prints them;
4. runs the ten laboratory tests (``../shared/data/karlsruhe-fine-sand``) with the
   extension and with the published law, each test from its own e0 and p0;
5. writes into ``demos/report/critical_state/`` (``--out``): ``criteria.csv`` (one row per
   run), ``criteria.json`` (each criterion: measured value, limit, met or not),
   ``criteria.png`` (q/p and e against the axial strain, per pressure),
   ``critical_state_line.png`` (the end states in the e-ln p plane with the fitted line),
   ``lab_tests.csv`` and ``lab_tests.png`` (laboratory, published law, extension); with
   ``--long``, ``long_shear.csv`` (dense and loose specimens sheared to 100 %).

Signs: soil mechanics (compression positive); strains of the laboratory comparison are
engineering strains as in the data, those of the criteria runs logarithmic (the model's).
Exit status 2 with one line for a bad input (missing file, unwritable folder).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from h3d_fenicsx.cli import check_writable_folder  # noqa: E402
from h3d_fenicsx.law.parameters import H3DParameters  # noqa: E402
from h3d_fenicsx.point import calibrate as cal  # noqa: E402
from h3d_fenicsx.point import labdata  # noqa: E402

#: The shipped file (a bare name: found in the installed package, also in the image).
PARAMS = "karlsruhe-fine-sand-turnover.toml"
PUBLISHED = REPO / "demos" / "report" / "calibration" / "fitted.toml"
DATA = REPO.parent / "shared" / "data" / "karlsruhe-fine-sand"
OUT = REPO / "demos" / "report" / "critical_state"
TESTS = ("TMD2", "TMD4", "TMD7", "TMD9", "TMD12", "TMD14", "TMD17", "TMD19", "TMD22", "TMD24")

P0S = (50e3, 100e3, 200e3, 400e3)
E0S = (0.70, 0.85, 1.00)
UNDRAINED = ((0.80, 100e3), (0.90, 100e3), (0.80, 300e3), (0.90, 300e3))
EPS_MAX = 0.40
WINDOW = (0.30, 0.40)
#: The criteria of a critical state (demos/report/critical_state.md).
LIMITS = dict(range_q_over_p=0.02, range_e=0.005, unique_e=0.01, unique_q_over_p=0.03,
              line_residual=0.01, liquefied_p=10e3, lab_q=0.10, lab_ev=0.01)


#: Running medians over this many increments (1.1 % of axial strain at 1e-3).
N_MEDIAN = 11


def running_median(x: np.ndarray, n: int = N_MEDIAN) -> np.ndarray:
    """Running median over ``n`` increments, full windows only (``len(x) - n + 1`` values,
    centred on ``x[n // 2:len(x) - n // 2]``): the one-step drops of q after buckling
    cascades removed, to show the trend they ride on."""
    return np.median(np.lib.stride_tricks.sliding_window_view(np.asarray(x, float), n), axis=1)


def _centres(x: np.ndarray, n: int = N_MEDIAN) -> np.ndarray:
    h = n // 2
    return x[h:len(x) - h]


def spec(kind: str, p0: float, e_lab: float, orientations: str) -> cal.RunSpec:
    """A criteria run: 2e-4 axial increments to 2 %, then 1e-3 to 40 % (the calibration's
    schedule, continued)."""
    return cal.RunSpec(f"{kind} {p0 / 1e3:.0f} kPa e0 {e_lab:.2f}", kind, p0, e_lab, EPS_MAX, 0.0,
                       1e-3, 2e-4, 0.02, orientations, orientations.startswith("axisym"))


def measure_run(run: dict) -> dict:
    """End state and stationarity of one run (NaN where it stopped early)."""
    if run.get("error") or "eps_a" not in run:
        return dict(reached=0.0, error=run.get("error"))
    ea, q, p, e = run["eps_a"], run["q"], run["p"], run["e"]
    eta = np.divide(q, p, out=np.full_like(q, np.nan), where=p > 0)
    out = dict(reached=float(ea[-1]), e_start=float(e[0]), p_end=float(p[-1]),
               q_end=float(q[-1]), e_end=float(e[-1]), eta_end=float(eta[-1]),
               eta_peak=float(np.nanmax(eta)), eps_peak_q=float(ea[int(np.nanargmax(q))]),
               eps_v_end=float(run["eps_v"][-1]), p_min=float(np.min(p)),
               failed=run.get("failed"))
    if len(ea) > 2 * N_MEDIAN:
        rm, c = running_median(eta), _centres(ea)
        # the trend: its peak and its value at the end (the last full window)
        out.update(eta_peak_median=float(np.max(rm)), eta_end_median=float(rm[-1]))
        m = (ea >= WINDOW[0] - 1e-9) & (ea <= WINDOW[1] + 1e-9)
        mc = (c >= WINDOW[0] - 1e-9) & (c <= WINDOW[1] + 1e-9)
        if ea[-1] >= WINDOW[1] - 1e-9 and mc.sum() > 2:
            out.update(range_eta=float(np.ptp(eta[m])), range_eta_median=float(np.ptp(rm[mc])),
                       range_e=float(np.ptp(e[m])))
    return out


def criteria(drained: dict, undrained: dict) -> dict:
    """The criteria from the measured runs (keys: (p0, e0))."""
    c: dict = {}
    full = [r for r in drained.values() if "range_e" in r]
    c["drained runs reaching 40 %"] = dict(value=len(full), limit=len(drained),
                                          met=len(full) == len(drained))
    if full:
        for key, name, lim in (("range_eta", "max range of q/p over 30-40 %", "range_q_over_p"),
                               ("range_eta_median", "same, after a running median of 11",
                                "range_q_over_p"),
                               ("range_e", "max range of e over 30-40 %", "range_e")):
            v = max(r[key] for r in full)
            c[name] = dict(value=v, limit=LIMITS[lim], met=v <= LIMITS[lim])
    de, deta = [], []
    for p0 in P0S:
        a, b = drained.get((p0, 0.70), {}), drained.get((p0, 1.00), {})
        if "range_e" in a and "range_e" in b:
            de.append(abs(a["e_end"] - b["e_end"]))
            deta.append(abs(a["eta_end_median"] - b["eta_end_median"]))
    if de:
        c["max |e(0.70) - e(1.00)| at 40 %"] = dict(value=max(de), limit=LIMITS["unique_e"],
                                                     met=max(de) <= LIMITS["unique_e"])
        c["max |q/p(0.70) - q/p(1.00)| at 40 % (running median)"] = dict(
            value=max(deta), limit=LIMITS["unique_q_over_p"],
            met=max(deta) <= LIMITS["unique_q_over_p"])
    ends = [(r["p_end"], r["e_end"]) for r in full]
    liquefied = [k for k, r in undrained.items() if r.get("p_min", 0.0) < LIMITS["liquefied_p"]]
    ends += [(r["p_end"], r["e_end"]) for k, r in undrained.items()
             if k not in liquefied and r.get("reached", 0.0) >= EPS_MAX - 1e-9]
    if len(ends) >= 3:
        lp = np.log(np.array([x[0] for x in ends]) / 1e3)
        ee = np.array([x[1] for x in ends])
        slope, gamma = np.polyfit(lp, ee, 1)
        res = float(np.abs(ee - (gamma + slope * lp)).max())
        c["e-ln p line: max residual"] = dict(value=res, limit=LIMITS["line_residual"],
                                              met=res <= LIMITS["line_residual"],
                                              Gamma_at_1kPa=float(gamma), lambda_=float(-slope),
                                              points=len(ends))
    c["undrained tests liquefied (p < 10 kPa)"] = dict(value=len(liquefied), limit=None,
                                                       met=None)
    loose = [drained[(p0, 1.00)] for p0 in P0S if "eta_peak" in drained.get((p0, 1.00), {})]
    dense = [drained[(p0, 0.70)] for p0 in P0S if "eta_peak" in drained.get((p0, 0.70), {})]
    # on the trend (running median): one-step drops and their recoveries are not peaks
    lp_ok = [r["eta_peak_median"] - r["eta_end_median"] <= 0.02
             and r["e_end"] < r["e_start"] for r in loose]
    c["loose (1.00): contract, no drained peak (of 4)"] = dict(value=sum(lp_ok), limit=4,
                                                              met=sum(lp_ok) == 4)
    dp_ok = [r["eta_peak_median"] - r["eta_end_median"] >= 0.05
             and r["e_end"] > r["e_start"] for r in dense]
    c["dense (0.70): peak, dilate, soften (of 4)"] = dict(value=sum(dp_ok), limit=4,
                                                         met=sum(dp_ok) == 4)
    # H3D-NOTES §5 features
    peaks = [drained[(p0, 0.70)].get("eta_peak", math.nan) for p0 in P0S]
    c["dense peak q/p at 50/100/200/400 kPa (falls with p0)"] = dict(
        value=peaks, limit=None, met=bool(np.all(np.diff(peaks) < 0)))
    c["dense: axial strain at the peak of q (%)"] = dict(
        value=[100 * drained[(p0, 0.70)].get("eps_peak_q", math.nan) for p0 in P0S],
        limit=None, met=None)
    at100 = [drained[(100e3, e0)] for e0 in E0S]
    stronger = all(a["eta_peak"] > b["eta_peak"] for a, b in zip(at100, at100[1:], strict=False))
    dilatant = all(a["eps_v_end"] < b["eps_v_end"] for a, b in zip(at100, at100[1:], strict=False))
    c["denser is stronger and more dilatant (100 kPa)"] = dict(
        value=[[r["eta_peak"] for r in at100], [100 * r["eps_v_end"] for r in at100]],
        limit=None, met=stronger and dilatant)
    return c


def isotropic_check(params: H3DParameters, orientations: str) -> dict:
    """No sliding or buckling after isotropic compression (H3D-NOTES §5)."""
    from h3d_fenicsx import point as dr

    mat = dr.make_h3d_material(params.with_overrides(orientations=orientations))
    res = dr.isotropic_compression(mat, 400e3, options=dr.DriverOptions(axisymmetric=True))
    q = mat.quantities(res.state)
    return dict(sliding=float(q["sliding_fraction"][0]), buckled=float(q["buckled_fraction"][0]))


def lab_comparison(runner, laws: dict, data: Path):
    """The ten tests with each law at its own fit settings: errors and curves."""
    opts = cal.ObjectiveOptions()
    tests = [labdata.read_test(data / f"{n}.dat", fmt="kfs") for n in TESTS]
    targets = [cal.prepare_target(t, opts) for t in tests]
    out = {}
    for name, (params, oset) in laws.items():
        settings = cal.FitSettings(orientations=oset)
        tasks = [(cal.run_spec(tg, opts, settings), params.to_dict()) for tg in targets]
        runs = runner.map(tasks)
        curves = [cal.model_curve(r, opts.strain_measure) for r in runs]
        errors = [cal.test_errors(tg, c) for tg, c in zip(targets, curves, strict=True)]
        out[name] = (curves, errors)
    return tests, out


def plot_criteria(drained_runs, undrained_runs, crit, path_curves, path_line):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(2, len(P0S), figsize=(16, 7), sharex=True)
    colours = {0.70: "tab:blue", 0.85: "tab:green", 1.00: "tab:red"}
    for j, p0 in enumerate(P0S):
        for e0 in E0S:
            r = drained_runs[(p0, e0)]
            if "eps_a" not in r:
                continue
            ea = 100 * r["eps_a"]
            eta = r["q"] / r["p"]
            ax[0, j].plot(ea, eta, color=colours[e0], lw=0.6, alpha=0.45)
            ax[0, j].plot(_centres(ea), running_median(eta), color=colours[e0], lw=1.6,
                          label=f"e0 = {e0:.2f}")
            ax[1, j].plot(ea, r["e"], color=colours[e0], lw=1.6)
        for a in ax[:, j]:
            a.axvspan(100 * WINDOW[0], 100 * WINDOW[1], color="0.92", zorder=0)
            a.grid(True, alpha=0.3)
        ax[0, j].set(title=f"drained, p0 = {p0 / 1e3:.0f} kPa", ylabel="q/p")
        ax[1, j].set(xlabel="axial strain (%)", ylabel="void ratio e")
    ax[0, 0].legend(fontsize=8)
    fig.suptitle("Renewal 'turnover': q/p (thin: every step; thick: running median of 11) "
                 "and e to 40 %; shaded: the stationarity window", fontsize=10)
    fig.tight_layout()
    fig.savefig(path_curves, dpi=100)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(7, 5))
    for (_, e0), r in drained_runs.items():
        if "eps_a" in r:
            ax.plot(r["p"] / 1e3, r["e"], color=colours[e0], lw=0.7, alpha=0.6)
            ax.plot(r["p"][-1] / 1e3, r["e"][-1], "o", color=colours[e0], ms=5)
    for r in undrained_runs.values():
        if "eps_a" in r:
            ax.plot(r["p"] / 1e3, r["e"], color="0.4", lw=0.8, ls="--")
            ax.plot(r["p"][-1] / 1e3, r["e"][-1], "s", color="0.2", ms=5)
    line = crit.get("e-ln p line: max residual")
    if line:
        ps = np.geomspace(30, 5000, 50)
        ax.plot(ps, line["Gamma_at_1kPa"] - line["lambda_"] * np.log(ps), "k-", lw=1,
                label=f"fit: e = {line['Gamma_at_1kPa']:.3f} - {line['lambda_']:.4f} ln(p/kPa); "
                      f"max residual {line['value']:.3f}")
        ax.legend(fontsize=8)
    ax.set_xscale("log")
    ax.set(xlabel="mean stress p (kPa)", ylabel="void ratio e",
           title="end states at 40 %: drained (circles, colour = e0), undrained (squares)")
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path_line, dpi=100)
    plt.close(fig)


def plot_lab(tests, results, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(4, 5, figsize=(18, 12))
    styles = {"published law": dict(color="tab:gray", lw=1.3, ls="--"),
              "extension (turnover)": dict(color="tab:red", lw=1.6)}
    for i, t in enumerate(tests):
        aq = ax[2 * (i // 5), i % 5]
        av = ax[2 * (i // 5) + 1, i % 5]
        aq.plot(100 * t.eps_a, t.q / 1e3, "o", ms=2, color="0.3", label="laboratory")
        av.plot(100 * t.eps_a, 100 * t.eps_v, "o", ms=2, color="0.3")
        title = [f"{t.name}: p0 {t.p0 / 1e3:.0f} kPa, e0 {t.e0:.3f}"]
        for name, (curves, errors) in results.items():
            c = curves[i]
            if c is not None:
                aq.plot(100 * c["eps_a"], c["q"] / 1e3, label=name, **styles[name])
                av.plot(100 * c["eps_a"], 100 * c["eps_v"], **styles[name])
            e = errors[i]
            title.append(f"{name.split()[0]}: q {100 * e['mean_err_q']:.1f} %, "
                         f"ev {100 * e['mean_err_ev']:.2f} %")
        aq.set(title="\n".join(title), ylabel="q (kPa)", xlim=(0, 25))
        av.set(xlabel="axial strain (%)", ylabel="eps_v (%) [contraction +]", xlim=(0, 25))
        av.invert_yaxis()
        for a in (aq, av):
            a.grid(True, alpha=0.3)
            a.title.set_fontsize(8)
    ax[0, 0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


#: The long-shear runs (p0, e0) and the strains of their table.
LONG = ((100e3, 0.70), (100e3, 1.00), (400e3, 0.70), (400e3, 1.00))
LONG_AT = (0.20, 0.40, 0.60, 0.80, 0.99)


def long_shear(runner, params: H3DParameters, oset: str, path: Path) -> None:
    """Drained to 100 % axial strain: e and the running median of q/p at LONG_AT."""
    t0 = time.perf_counter()
    print("long shear: 4 runs to 100 % axial strain", flush=True)
    tasks = []
    for p0, e0 in LONG:
        tasks.append((dataclasses.replace(spec("drained", p0, e0, oset), eps_max=1.0),
                      params.to_dict()))
    runs = runner.map(tasks)
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["p0_kPa", "e0"] + [f"{k}_{100 * x:.0f}" for x in LONG_AT
                                       for k in ("e", "q_over_p_median")])
        for (p0, e0), run in zip(LONG, runs, strict=True):
            if run.get("error") or "eps_a" not in run:
                print(f"  {p0 / 1e3:.0f} kPa, e0 {e0:.2f}: not run ({run.get('error')})")
                continue
            ea, e = run["eps_a"], run["e"]
            rm, c = running_median(run["q"] / run["p"]), _centres(ea)
            row = []
            for x in LONG_AT:
                row += [float(e[int(np.argmin(abs(ea - x)))]),
                        float(rm[int(np.argmin(abs(c - x)))])]
            w.writerow([p0 / 1e3, e0] + [f"{v:.5f}" for v in row])
            cells = " | ".join(f"{row[2 * i]:.3f} / {row[2 * i + 1]:.2f}"
                               for i in range(len(LONG_AT)))
            print(f"  {p0 / 1e3:.0f} kPa, e0 {e0:.2f}: e / q/p at "
                  f"{', '.join(f'{100 * x:.0f}' for x in LONG_AT)} %: {cells}")
    print(f"  done in {time.perf_counter() - t0:.0f} s", flush=True)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--params", default=PARAMS,
                    help="parameter file with the renewal (default: the shipped "
                         "h3d_fenicsx/data/karlsruhe-fine-sand-turnover.toml)")
    ap.add_argument("--published", default=str(PUBLISHED),
                    help="the published law's fit (for the laboratory comparison)")
    ap.add_argument("--orientations", default=None,
                    help="set of the runs (default: the one the parameter file was fitted "
                         "with, axisym:16x16+sym)")
    ap.add_argument("--data", default=str(DATA), help="folder of TMD*.dat")
    ap.add_argument("--out", default=str(OUT), help="results folder")
    ap.add_argument("--jobs", type=int, default=2, help="worker processes")
    ap.add_argument("--no-lab", action="store_true", help="skip the laboratory comparison")
    ap.add_argument("--long", action="store_true",
                    help="also shear dense and loose specimens at 100 and 400 kPa to 100 %% "
                         "axial strain (long_shear.csv): where one critical state is reached")
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        params = H3DParameters.from_toml(args.params)
        published = H3DParameters.from_toml(args.published)
        if params.renewal == "none":
            raise ValueError(f"parameter file {args.params!r} has renewal = 'none': the "
                             "criteria need a renewal (e.g. renewal = 'turnover')")
        data = Path(args.data)
        if not args.no_lab and not all((data / f"{n}.dat").is_file() for n in TESTS):
            raise FileNotFoundError(f"--data {str(data)!r}: the ten files {TESTS[0]}.dat ... "
                                    f"{TESTS[-1]}.dat are not all there")
        out = Path(args.out)
        check_writable_folder(out, "results folder")
    except (ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    oset = args.orientations or FIT_SET
    t0 = time.perf_counter()
    # compile (or load) the kernels here once, not in every worker at the same time
    from h3d_fenicsx.law.h3d import H3DMaterial
    from h3d_fenicsx.warmup import _exercise

    _exercise(H3DMaterial(params.with_overrides(orientations="product:2x2x2")))
    drained_keys = [(p0, e0) for p0 in P0S for e0 in E0S]
    und_keys = [(p0, e0) for e0, p0 in UNDRAINED]
    tasks = [(spec("drained", p0, e0, oset), params.to_dict()) for p0, e0 in drained_keys]
    tasks += [(spec("undrained", p0, e0, oset), params.to_dict()) for p0, e0 in und_keys]
    print(f"criteria: {len(tasks)} runs to {100 * EPS_MAX:.0f} % axial strain, set {oset}, "
          f"{args.jobs} workers (about 1-2 minutes)", flush=True)
    with cal.ModelRunner(args.jobs) as runner:
        runs = runner.map(tasks)
        print(f"  done in {time.perf_counter() - t0:.0f} s", flush=True)
        broken = [(t[0].name, r["error"]) for t, r in zip(tasks, runs, strict=True)
                  if r.get("error")]
        if broken:
            print(f"error: the run '{broken[0][0]}' could not be made: {broken[0][1]}",
                  file=sys.stderr)
            return 1
        dr_runs = dict(zip(drained_keys, runs[:len(drained_keys)], strict=True))
        un_runs = dict(zip(und_keys, runs[len(drained_keys):], strict=True))
        dr_m = {k: measure_run(r) for k, r in dr_runs.items()}
        un_m = {k: measure_run(r) for k, r in un_runs.items()}
        crit = criteria(dr_m, un_m)
        crit["isotropic compression to 400 kPa: sliding and buckled fractions"] = dict(
            value=isotropic_check(params, oset), limit=0.0, met=None)
        iso = crit["isotropic compression to 400 kPa: sliding and buckled fractions"]
        iso["met"] = iso["value"]["sliding"] == 0.0 and iso["value"]["buckled"] == 0.0
        lab = None
        if not args.no_lab:
            t1 = time.perf_counter()
            print("laboratory: ten tests with the extension and with the published law "
                  "(about 1 minute)", flush=True)
            laws = {"published law": (published, PUBLISHED_SET),
                    "extension (turnover)": (params, oset)}
            lab = lab_comparison(runner, laws, data)
            print(f"  done in {time.perf_counter() - t1:.0f} s", flush=True)
        if args.long:
            long_shear(runner, params, oset, out / "long_shear.csv")
    with (out / "criteria.csv").open("w", newline="") as f:
        keys = ["kind", "p0_kPa", "e0", "reached", "e_start", "e_end", "p_end", "eta_end",
                "eta_end_median", "eta_peak", "eta_peak_median", "eps_peak_q", "eps_v_end",
                "range_eta",
                "range_eta_median", "range_e", "p_min", "failed"]
        w = csv.DictWriter(f, fieldnames=keys, extrasaction="ignore")
        w.writeheader()
        for kind, table in (("drained", dr_m), ("undrained", un_m)):
            for (p0, e0), r in table.items():
                w.writerow({"kind": kind, "p0_kPa": p0 / 1e3, "e0": e0, **r})
    if lab is not None:
        tests, results = lab
        summary = {}
        with (out / "lab_tests.csv").open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["test", "p0_kPa", "e0", "law", "mean_err_q_pct_of_peak",
                        "mean_err_ev_pct"] + [f"err_q_{s}" for s in cal.REPORT_STRAINS])
            for name, (_, errors) in results.items():
                for t, e in zip(tests, errors, strict=True):
                    w.writerow([t.name, f"{t.p0 / 1e3:.1f}", f"{t.e0:.4f}", name,
                                f"{100 * e['mean_err_q']:.2f}", f"{100 * e['mean_err_ev']:.3f}"]
                               + [f"{100 * e[f'err_q_{cal.compare._pct(s)}']:.2f}"
                                  for s in cal.REPORT_STRAINS])
                mq = float(np.nanmean([e["mean_err_q"] for e in errors]))
                mv = float(np.nanmean([e["mean_err_ev"] for e in errors]))
                summary[name] = (mq, mv)
        crit["laboratory: mean q error (% of peak) / mean eps_v error (%)"] = dict(
            value={k: [100 * v[0], 100 * v[1]] for k, v in summary.items()},
            limit=[100 * LIMITS["lab_q"], 100 * LIMITS["lab_ev"]],
            met=summary["extension (turnover)"][0] <= LIMITS["lab_q"]
            and summary["extension (turnover)"][1] <= LIMITS["lab_ev"])
        plot_lab(tests, results, out / "lab_tests.png")
    plot_criteria(dr_runs, un_runs, crit, out / "criteria.png", out / "critical_state_line.png")
    meta = dict(params=str(args.params), renewal=params.to_dict(), orientations=oset,
                wall_s=time.perf_counter() - t0)
    (out / "criteria.json").write_text(json.dumps(dict(meta=meta, criteria=crit), indent=1,
                                                  default=float) + "\n")
    print("\ncriteria:")
    for name, c in crit.items():
        verdict = {True: "met", False: "NOT met", None: ""}[c["met"]]
        print(f"  {name}: {_show(c['value'])}"
              + (f" (limit {_show(c['limit'])})" if c["limit"] is not None else "")
              + (f"  {verdict}" if verdict else ""))
    print(f"\nwrote {out} in {time.perf_counter() - t0:.0f} s")
    return 0


def _show(v):
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k}: {_show(x)}" for k, x in v.items()) + "}"
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_show(x) for x in v) + "]"
    return str(v)


#: Sets the two fits were made with (the calibration's fast path).
FIT_SET = "axisym:16x16+sym"
PUBLISHED_SET = "axisym:48x48+sym"

if __name__ == "__main__":
    sys.exit(main())
