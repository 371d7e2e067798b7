"""Rough fit of a prototype mechanism to the ten Karlsruhe fine sand drained tests.

One parameter set for the sand; each test runs from its own e0 and p0 (the model's
stress-free e0 is chosen so that its void ratio after isotropic compression to p0 is
the laboratory e0, as ``h3d-calibrate`` does). Errors, as in the calibration report
(``demos/report/calibration``): q in % of the test's peak and eps_v in absolute %, at
eps_a = 1, 2, 5, 10, 15, 20 % (where the test reaches them), engineering strains (the
model's logarithmic strains converted, eps = 1 - exp(-eps_log)).

Objective (Nelder-Mead on a few parameters, bounded by clipping): mean over the tests
of mean(|q err| / 100) + mean(|eps_v err|) / 2 %, i.e. q within 10 % of the peak weighs
as much as eps_v within 0.2 %.

Usage::

    PYTHONPATH=. NUMBA_CACHE_DIR=/tmp/numba-cs nice -n 10 python3 \
        prototypes/critical_state/fit_lab.py --mech turnover --fit kn_over_r_g,phi_g,p1 \
        --start '{"p1": 0.01, "p2": 1}' --out prototypes/critical_state/results/fit
"""

from __future__ import annotations

import argparse
import csv
import glob
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
from scipy.optimize import minimize

sys.path.insert(0, str(Path(__file__).resolve().parent))
from point import Law, drained  # noqa: E402

from h3d_fenicsx.point.labdata import monotonic_envelope, read_test  # noqa: E402

LAB = "/work/shared/data/karlsruhe-fine-sand/TMD*.dat"
EPS = (0.01, 0.02, 0.05, 0.10, 0.15, 0.20)
BOUNDS = {"kn_over_r_g": (1e7, 1e10), "kt_over_kn": (0.05, 1.5), "phi_g": (10.0, 50.0),
          "p1": (1e-3, 0.2), "p2": (0.0, 2.0)}
LOG = {"kn_over_r_g"}


def load_tests():
    tests = []
    for f in sorted(glob.glob(LAB), key=lambda s: int(Path(s).stem[3:])):
        t = read_test(f)
        i = monotonic_envelope(t.eps_a)
        tests.append(dict(name=t.name, e0=t.e0, p0=t.p0, eps_a=t.eps_a[i], q=t.q[i],
                          eps_v=t.eps_v[i], qpeak=float(np.max(t.q))))
    return tests


def errors(law: Law, t, eps_max=0.235):
    """Errors at EPS; NaN where the lab test stops earlier, +-inf where the model run
    failed before (log strain 0.235 = engineering 20.9 %)."""
    r = drained(law, t["e0"], t["p0"], eps_max=eps_max)
    ea = 1.0 - np.exp(-r["eps_a"])  # engineering strains
    ev = 1.0 - np.exp(-r["eps_v"])
    eq, ee = [], []
    for x in EPS:
        if t["eps_a"][-1] < x:
            eq.append(math.nan)
            ee.append(math.nan)
            continue
        if ea.size == 0 or ea[-1] < x:
            eq.append(math.inf)
            ee.append(math.inf)
            continue
        ql = np.interp(x, t["eps_a"], t["q"])
        vl = np.interp(x, t["eps_a"], t["eps_v"])
        eq.append(100.0 * (np.interp(x, ea, r["q"]) - ql) / t["qpeak"])
        ee.append(100.0 * (np.interp(x, ea, ev) - vl))
    return np.array(eq), np.array(ee), r


def objective(law, tests):
    tot = 0.0
    for t in tests:
        eq, ee, r = errors(law, t)
        eq = np.where(np.isinf(eq), 100.0, eq)  # a collapsed run counts as 100 %
        ee = np.where(np.isinf(ee), 5.0, ee)
        tot += np.nanmean(np.abs(eq)) / 100.0 + np.nanmean(np.abs(ee)) / 2.0
    return tot / len(tests)


def make_law(base: dict, names, x):
    kw = dict(base)
    for n, v in zip(names, x, strict=True):
        lo, hi = BOUNDS[n]
        v = math.exp(v) if n in LOG else v
        kw[n] = min(max(v, lo), hi)
    return Law(**kw).build()


def report(law, tests, out: Path, tag):
    rows = []
    curves = []
    for t in tests:
        eq, ee, r = errors(law, t)
        rows.append(dict(test=t["name"], p0_kPa=t["p0"] / 1e3, e0=t["e0"],
                         **{f"q{int(100 * x)}": v for x, v in zip(EPS, eq, strict=True)},
                         **{f"ev{int(100 * x)}": v for x, v in zip(EPS, ee, strict=True)},
                         mean_q=float(np.nanmean(np.abs(eq))),
                         mean_ev=float(np.nanmean(np.abs(ee)))))
        curves.append((t, r))
    with open(out / f"lab_{tag}.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        for row in rows:
            w.writerow({k: (f"{v:.4g}" if isinstance(v, float) else v) for k, v in row.items()})
    mq = float(np.mean([r["mean_q"] for r in rows]))
    me = float(np.mean([r["mean_ev"] for r in rows]))
    _plot(curves, out / f"lab_{tag}.png", f"{tag}: mean |q err| {mq:.1f} % of peak, "
          f"mean |eps_v err| {me:.2f} %")
    return rows, mq, me


def _plot(curves, path, title):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(2, 5, figsize=(18, 7))
    for i, (t, r) in enumerate(curves):
        a = ax.flat[i]
        ea = 100 * (1 - np.exp(-r["eps_a"]))
        a.plot(100 * t["eps_a"], t["q"] / 1e3, "k-", lw=1, label="lab q")
        a.plot(ea, r["q"] / 1e3, "r-", lw=1, label="model q")
        b = a.twinx()
        b.plot(100 * t["eps_a"], 100 * t["eps_v"], "k--", lw=0.8)
        b.plot(ea, 100 * (1 - np.exp(-r["eps_v"])), "r--", lw=0.8)
        b.set_ylabel("eps_v (%), dashed", fontsize=7)
        a.set_title(f"{t['name']} e0={t['e0']:.3f} p0={t['p0'] / 1e3:.0f}", fontsize=9)
        a.set_xlim(0, 21)
        a.set_xlabel("eps_a (%)", fontsize=7)
        a.set_ylabel("q (kPa)", fontsize=7)
    ax.flat[0].legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--mech", default="turnover")
    ap.add_argument("--fit", default="kn_over_r_g,phi_g,p1")
    ap.add_argument("--start", default="{}", help="JSON dict of starting Law values")
    ap.add_argument("--set", default="axisym:16x16+sym")
    ap.add_argument("--maxfev", type=int, default=120)
    ap.add_argument("--out", default="prototypes/critical_state/results/fit")
    ap.add_argument("--tag", default="")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    tests = load_tests()
    base = dict(mech=args.mech, orientations=args.set)
    base.update(json.loads(args.start))
    names = [n for n in args.fit.split(",") if n]
    x0 = []
    for n in names:
        v = base.get(n, getattr(Law, n))
        x0.append(math.log(v) if n in LOG else v)
    hist = []
    t0 = time.time()

    def f(x):
        law = make_law(base, names, x)
        val = objective(law, tests)
        hist.append((val, *x))
        print(f"{len(hist):4d} {val:.5f} " + " ".join(
            f"{n}={getattr(law, n):.5g}" for n in names) + f"  ({time.time() - t0:.0f} s)",
            flush=True)
        return val

    if names:
        simplex = [np.array(x0)]
        for i, n in enumerate(names):
            x = np.array(x0, dtype=float)
            if n in LOG:
                x[i] += 0.4
            elif n == "p1":
                x[i] += 0.5 * x0[i]
            else:
                x[i] += 0.15 * (BOUNDS[n][1] - BOUNDS[n][0])
            simplex.append(x)
        res = minimize(f, np.array(x0), method="Nelder-Mead",
                       options=dict(maxfev=args.maxfev, initial_simplex=np.array(simplex),
                                    xatol=1e-3, fatol=1e-4))
        xbest = res.x
    else:
        xbest = np.array(x0)
    law = make_law(base, names, xbest)
    tag = args.tag or args.mech
    rows, mq, me = report(law, tests, out, tag)
    params = {n: getattr(law, n) for n in ("mech", "p1", "p2", "kn_over_r_g", "kt_over_kn",
                                           "phi_g", "orientations")}
    summary = dict(params=params, mean_q=mq, mean_ev=me, objective=objective(law, tests))
    (out / f"lab_{tag}.json").write_text(json.dumps(summary, indent=1))
    print(json.dumps(dict(params=params, mean_q=mq, mean_ev=me)))
    for r in rows:
        print(r["test"], f"q {r['mean_q']:.1f} %  ev {r['mean_ev']:.2f} %")


if __name__ == "__main__":
    main()
