"""Calibrate the 3D-H law on the ten Karlsruhe fine sand tests, and the studies.

Three jobs, all writing into ``demos/report/calibration/``:

``python demos/calibrate_kfs.py``
    The baseline: ``h3d-calibrate`` on the ten drained tests of
    ``/work/shared/data/karlsruhe-fine-sand`` (or ``--data DIR``), fitting kn_over_r_g,
    kt_over_kn and phi_g from the shipped set, with the command's defaults; outputs in
    ``demos/report/calibration/`` (``fitted.toml``, ``report.md``, ``report.csv``,
    ``objective.csv``, one PNG per test). ``--global`` adds the differential-evolution stage
    (outputs in ``.../calibration/global/``); ``--weights q=1,ev=0.25`` etc. pass through
    (``--name`` picks a sub-folder).
``python demos/calibrate_kfs.py --study``
    What the fit's numerical settings cost in accuracy, at the parameters of
    ``--params`` (default: the baseline's ``fitted.toml``), on four tests (loose and dense,
    100 and 300 kPa): each candidate orientation set and increment schedule against the
    package's default set (``turned:40x40x40+sym``, general path along x1) at increments of
    1e-4; errors of q (fraction of the peak) and eps_v (absolute) at the laboratory
    readings (0-20 %), and the change of each test's share of the objective; the
    ``+sym`` reduction of the ``axisym`` sets against the full set; the time to build each
    set. Writes ``study.csv``, ``study.md`` and ``study.png``.
``python demos/calibrate_kfs.py --timing``
    Wall time of the local fit with ``--jobs 1`` and ``--jobs 2`` (same result).

Run long jobs with ``nice``; the machine's other work makes the times noisy.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from h3d_fenicsx.law.parameters import H3DParameters  # noqa: E402
from h3d_fenicsx.point import calibrate as cal  # noqa: E402
from h3d_fenicsx.point import labdata  # noqa: E402

OUT = REPO / "demos" / "report" / "calibration"
DATA = Path("/work/shared/data/karlsruhe-fine-sand")
TESTS = ("TMD2", "TMD4", "TMD7", "TMD9", "TMD12", "TMD14", "TMD17", "TMD19", "TMD22", "TMD24")
STUDY_TESTS = ("TMD2", "TMD4", "TMD22", "TMD24")
FIT = "kn_over_r_g,kt_over_kn,phi_g"
#: (orientation set, d_eps_start, eps_start, d_eps): the candidates of the study.
CANDIDATES = [
    ("axisym:32x32+sym", 2e-4, 0.02, 1e-3),
    ("axisym:48x48+sym", 2e-4, 0.02, 1e-3),
    ("axisym:64x64+sym", 2e-4, 0.02, 1e-3),
    ("axisym:48x48+sym", 5e-4, 0.0, 5e-4),
    ("axisym:48x48+sym", 1e-3, 0.0, 1e-3),
    ("axisym:48x48+sym", 2e-4, 0.0, 2e-4),
    ("axisym:48x48+sym", 1e-4, 0.02, 5e-4),
    ("axisym:64x64+sym", 5e-4, 0.0, 5e-4),
    ("default", 2e-4, 0.02, 1e-3),
]
REFERENCE = ("default", 1e-4, 0.0, 1e-4)
SYM_PAIR = ("axisym:48x48", "axisym:48x48+sym")


def files(data: Path, names=TESTS) -> list[str]:
    return [str(data / f"{n}.dat") for n in names]


def run_fit(args) -> int:
    out = OUT / args.name if args.name else (OUT / "global" if args.global_stage else OUT)
    argv = files(Path(args.data)) + ["--fit", FIT, "--out", str(out)]
    if args.global_stage:
        argv.append("--global")
    if args.weights:
        argv += ["--weights", args.weights]
    if args.jobs:
        argv += ["--jobs", str(args.jobs)]
    argv += args.extra
    print("h3d-calibrate " + " ".join(argv), flush=True)
    return cal.main(argv)


# -- the study ---------------------------------------------------------------------------


def _label(c) -> str:
    oset, d0, e0, d = c
    steps = f"{d0:g} to {100 * e0:g} %, then {d:g}" if e0 > 0 else f"{d:g}"
    return f"{oset} | {steps}"


def run_study(args) -> int:
    params_path = Path(args.params) if args.params else OUT / "fitted.toml"
    params = H3DParameters.from_toml(params_path)
    tests = [labdata.read_test(f) for f in files(Path(args.data), STUDY_TESTS)]
    opts = cal.ObjectiveOptions()
    targets = [cal.prepare_target(t, opts) for t in tests]
    pd = params.to_dict()
    # build times of the sets (one process, cold cache), before the runs
    from h3d_fenicsx.law.orientations import orientation_set

    build = {}
    for oset in sorted({c[0] for c in CANDIDATES} | set(SYM_PAIR) | {REFERENCE[0]}):
        t0 = time.perf_counter()
        o = orientation_set(oset)
        build[oset] = (time.perf_counter() - t0, o.size)
        print(f"built {oset}: {o.size} entries in {build[oset][0]:.1f} s", flush=True)
    runs = [REFERENCE] + CANDIDATES + [(SYM_PAIR[0], 2e-4, 0.02, 1e-3)]
    tasks, keys = [], []
    for c in runs:
        st = cal.FitSettings(orientations=c[0], d_eps_start=c[1], eps_start=c[2], d_eps=c[3])
        for tg in targets:
            tasks.append((cal.run_spec(tg, opts, st), pd))
            keys.append((c, tg.test.name))
    t0 = time.perf_counter()
    # one process by default: the sets built above are reused, so the run times are clean
    with cal.ModelRunner(args.jobs or 1) as runner:
        results = dict(zip(keys, runner.map(tasks), strict=True))
    print(f"{len(tasks)} runs in {time.perf_counter() - t0:.0f} s", flush=True)
    rows = []
    for c in CANDIDATES + [(SYM_PAIR[0], 2e-4, 0.02, 1e-3)]:
        per = []
        for tg in targets:
            name = tg.test.name
            ref = cal.model_curve(results[(REFERENCE, name)], "engineering")
            cur = cal.model_curve(results[(c, name)], "engineering")
            qr = cal.model_at(ref, "drained", tg.x, "q")
            qc = cal.model_at(cur, "drained", tg.x, "q")
            er = cal.model_at(ref, "drained", tg.x, "eps_v")
            ec = cal.model_at(cur, "drained", tg.x, "eps_v")
            peak = float(np.max(qr))
            dq = np.abs(qc - qr) / peak
            w = tg.weights
            f_ref = cal.test_errors(tg, ref)["objective"]
            f_cur = cal.test_errors(tg, cur)["objective"]
            per.append(dict(rms_q=math.sqrt(float(np.sum(w * dq**2))), max_q=float(np.max(dq)),
                            rms_ev=math.sqrt(float(np.sum(w * (ec - er) ** 2))),
                            max_ev=float(np.max(np.abs(ec - er))), dF=f_cur - f_ref, F_ref=f_ref,
                            wall=results[(c, name)]["wall_s"]))
        row = {"set": c[0], "d_eps_start": c[1], "eps_start": c[2], "d_eps": c[3],
               "entries": build[c[0]][1], "build_s": build[c[0]][0]}
        for k in ("rms_q", "max_q", "rms_ev", "max_ev"):
            row[k] = float(np.mean([p[k] for p in per])) if k.startswith("rms") else float(
                np.max([p[k] for p in per]))
        row["mean_abs_dF_rel"] = float(np.mean([abs(p["dF"]) / p["F_ref"] for p in per]))
        row["run_s"] = float(np.mean([p["wall"] for p in per]))
        rows.append(row)
    ref_wall = float(np.mean([results[(REFERENCE, tg.test.name)]["wall_s"] for tg in targets]))
    # +sym against the full axisym set, same increments
    sym = []
    for tg in targets:
        a = cal.model_curve(results[((SYM_PAIR[0], 2e-4, 0.02, 1e-3), tg.test.name)],
                            "engineering")
        b = cal.model_curve(results[(("axisym:48x48+sym", 2e-4, 0.02, 1e-3), tg.test.name)],
                            "engineering")
        n = min(len(a["q"]), len(b["q"]))
        sym.append(float(np.max(np.abs(a["q"][:n] - b["q"][:n])) / np.max(np.abs(a["q"]))))
    write_study(rows, sym, ref_wall, params_path, targets, results)
    return 0


def write_study(rows, sym, ref_wall, params_path, targets, results) -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    cols = list(rows[0])
    with (OUT / "study.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for r in rows:
            w.writerow([f"{r[c]:.6g}" if isinstance(r[c], float) else r[c] for c in cols])
    shown = params_path.relative_to(REPO) if params_path.is_relative_to(REPO) else params_path
    L = ["# Numerical settings of the fit: accuracy and cost", "",
         f"Parameters: `{shown}`"
         f"; tests {', '.join(STUDY_TESTS)} (loose/dense, 100/300 kPa), laboratory e0 and p0. "
         "Reference: the default set `turned:40x40x40+sym`, general path along x1, uniform "
         f"increments of 1e-4 ({ref_wall:.0f} s per test). Errors at the laboratory readings "
         "(0-20 %, weighted as in the objective): `rms q` / `max q` of |q - q_ref| / peak "
         "(mean / worst over the tests), `rms ev` / `max ev` of |eps_v - eps_v,ref| "
         "(absolute), `dF` the mean relative change of the tests' objective shares. `run` = "
         "seconds per run (one core), `build` = seconds to build the set (once per process).",
         "", "| set | increments | entries | rms q % | max q % | rms ev % | max ev % | dF % | "
         "run s | build s |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        steps = _label((r["set"], r["d_eps_start"], r["eps_start"], r["d_eps"])).split(" | ")[1]
        L.append(f"| `{r['set']}` | {steps}"
                 f" | {r['entries']} | {100 * r['rms_q']:.2f} | {100 * r['max_q']:.2f} | "
                 f"{100 * r['rms_ev']:.3f} | {100 * r['max_ev']:.3f} | "
                 f"{100 * r['mean_abs_dF_rel']:.1f} | {r['run_s']:.2f} | {r['build_s']:.1f} |")
    L += ["", "`+sym` reduction of the axisym set (`axisym:48x48` against `axisym:48x48+sym`, "
          "same increments): largest |q difference| / peak per test: "
          + ", ".join(f"{tg.test.name} {s:.1e}" for tg, s in zip(targets, sym, strict=True)), ""]
    (OUT / "study.md").write_text("\n".join(L))
    print("\n".join(L))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(2, len(targets), figsize=(4.5 * len(targets), 7))
    show = [REFERENCE, ("axisym:48x48+sym", 2e-4, 0.02, 1e-3), ("axisym:32x32+sym", 2e-4, 0.02,
                                                                  1e-3),
            ("axisym:48x48+sym", 1e-3, 0.0, 1e-3), ("default", 2e-4, 0.02, 1e-3)]
    for j, tg in enumerate(targets):
        for c in show:
            cur = cal.model_curve(results[(c, tg.test.name)], "engineering")
            lw = 2.0 if c == REFERENCE else 0.9
            ax[0, j].plot(100 * cur["eps_a"], cur["q"] / 1e3, lw=lw, label=_label(c))
            ax[1, j].plot(100 * cur["eps_a"], 100 * cur["eps_v"], lw=lw)
        ax[0, j].set(title=tg.test.name, xlabel="axial strain (%)", ylabel="q (kPa)")
        ax[1, j].set(xlabel="axial strain (%)", ylabel="eps_v (%) [contraction +]")
        ax[1, j].invert_yaxis()
    ax[0, 0].legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(OUT / "study.png", dpi=90)
    plt.close(fig)


# -- timing ------------------------------------------------------------------------------


def run_timing(args) -> int:
    res = {}
    for jobs in (1, 2):
        out = OUT / f"timing_jobs{jobs}"
        argv = files(Path(args.data)) + ["--fit", FIT, "--out", str(out), "--jobs", str(jobs),
                                         "--no-check", "--no-plots", "--quiet"]
        t0 = time.perf_counter()
        rc = cal.main(argv)
        res[jobs] = (rc, time.perf_counter() - t0, (out / "fitted.toml").read_text())
        print(f"--jobs {jobs}: exit {rc}, {res[jobs][1]:.0f} s", flush=True)
    same = res[1][2] == res[2][2]
    print(f"fitted.toml identical for --jobs 1 and 2: {same}")
    return 0 if same else 1


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", default=str(DATA), help="folder of TMD*.dat")
    ap.add_argument("--study", action="store_true", help="numerical settings study")
    ap.add_argument("--timing", action="store_true", help="--jobs 1 against --jobs 2")
    ap.add_argument("--global", dest="global_stage", action="store_true",
                    help="add the differential evolution stage")
    ap.add_argument("--weights", default=None, help="passed to h3d-calibrate")
    ap.add_argument("--name", default=None, help="sub-folder of demos/report/calibration")
    ap.add_argument("--params", default=None, help="study: parameters (default fitted.toml)")
    ap.add_argument("--jobs", type=int, default=None, help="worker processes")
    ap.add_argument("extra", nargs="*", help="more h3d-calibrate options (after --)")
    args = ap.parse_args(argv)
    if args.study:
        return run_study(args)
    if args.timing:
        return run_timing(args)
    return run_fit(args)


if __name__ == "__main__":
    sys.exit(main())
