"""The criteria at the material point for the renewal mechanisms of ``kernel_cs``.

For each mechanism (name, two parameters) and the law's other parameters:

* drained triaxial compression to 40 % axial strain, p0 = 50, 100, 200, 400 kPa,
  e0 = 0.70, 0.85, 1.00 (after consolidation);
* undrained (constant volume) to 40 %, e0 = 0.80, 0.90, p0 = 100, 300 kPa
  (liquefied if p < 10 kPa: reported, not used);
* stationarity over 30-40 %: max - min of q/p (<= 0.02) and of e (<= 0.005);
* uniqueness at each p0: |e(0.70) - e(1.00)| <= 0.01, |q/p| difference <= 0.03 at 40 %;
* loose (1.00): contracts, no drained peak (max q/p - end q/p <= 0.02);
  dense (0.70): peak (max - end >= 0.05), dilates (eps_v < 0 at the end);
* e-ln p: least-squares line e = Gamma - lambda ln p through the end states (drained
  and non-liquefied undrained); max |residual| <= 0.01.

Usage (from the repository root)::

    PYTHONPATH=. NUMBA_CACHE_DIR=/tmp/numba-cs nice -n 10 python3 \
        prototypes/critical_state/criteria.py --set axisym:16x16+sym --out results

writes ``criteria.csv`` (one row per mechanism), ``runs_<tag>.csv`` (end states) and
``curves_<tag>.png`` (q/p and e against axial strain, e-ln p) into ``--out``.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from point import Law, drained, undrained  # noqa: E402

P0S = (50e3, 100e3, 200e3, 400e3)
E0S = (0.70, 0.85, 1.00)
UNDRAINED = ((0.80, 100e3), (0.90, 100e3), (0.80, 300e3), (0.90, 300e3))

#: Mechanisms explored, with the parameters used for the table (tag, mech, p1, p2).
MECHANISMS = (
    ("none", "none", 0.0, 0.0),
    ("reform", "reform", 0.01, 1.0),
    ("fabric", "fabric", 0.02, 1.0),
    ("column", "column", 1.0, 1.0),
    ("turnover", "turnover", 0.01, 1.0),
)


def running_median(x, n=11):
    """Running median over n increments (1.1 % axial strain at 1e-3): removes the
    one-step drops of q after event cascades, which shrink with finer orientation sets."""
    h = n // 2
    xp = np.pad(x, h, mode="edge")
    return np.array([np.median(xp[i:i + n]) for i in range(len(x))])


def window(r, lo=0.30, hi=0.40):
    m = (r["eps_a"] >= lo - 1e-9) & (r["eps_a"] <= hi + 1e-9)
    return m


def evaluate(tag, law: Law, out: Path, with_undrained=True, plot=True, da=1e-3):
    runs = {}
    t0 = time.time()
    for p0 in P0S:
        for e0 in E0S:
            runs[(p0, e0)] = drained(law, e0, p0, da=da)
    und = {}
    if with_undrained:
        for e0, p0 in UNDRAINED:
            und[(p0, e0)] = undrained(law, e0, p0, da=da)
    wall = time.time() - t0
    rows = []
    stat_eta = []
    stat_e = []
    stat_eta_med = []
    ends = []  # (e, p) end states
    for (p0, e0), r in runs.items():
        ok = (not r["failed"]) and r["eps_a"].size and r["eps_a"][-1] >= 0.40 - 1e-9
        eta = r["q"] / r["p"]
        m = window(r)
        de = float(np.ptp(r["e"][m])) if ok and m.any() else math.nan
        deta = float(np.ptp(eta[m])) if ok and m.any() else math.nan
        stat_eta.append(deta)
        stat_eta_med.append(float(np.ptp(running_median(eta)[m])) if ok and m.any() else math.nan)
        stat_e.append(de)
        if ok:
            ends.append((r["e"][-1], r["p"][-1]))
        rows.append(dict(tag=tag, kind="drained", p0_kPa=p0 / 1e3, e0=e0,
                         reached=float(r["eps_a"][-1]) if r["eps_a"].size else 0.0,
                         eta_end=float(eta[-1]) if ok else math.nan,
                         e_end=float(r["e"][-1]) if ok else math.nan,
                         p_end_kPa=float(r["p"][-1]) / 1e3 if ok else math.nan,
                         eta_max=float(eta.max()) if eta.size else math.nan,
                         eps_a_at_peak=(float(r["eps_a"][np.argmax(r["q"])]) if eta.size
                                        else math.nan),
                         eps_v_end=float(r["eps_v"][-1]) if ok else math.nan,
                         range_eta_30_40=deta, range_e_30_40=de, liquefied=""))
    for (p0, e0), r in und.items():
        ok = r["eps_a"].size and r["eps_a"][-1] >= 0.40 - 1e-9 and not r["liquefied"]
        eta = r["q"] / r["p"]
        if ok:
            ends.append((r["e"][-1], r["p"][-1]))
        rows.append(dict(tag=tag, kind="undrained", p0_kPa=p0 / 1e3, e0=e0,
                         reached=float(r["eps_a"][-1]),
                         eta_end=float(eta[-1]), e_end=float(r["e"][-1]),
                         p_end_kPa=float(r["p"][-1]) / 1e3, eta_max=float(eta.max()),
                         eps_a_at_peak=float(r["eps_a"][np.argmax(r["q"])]),
                         eps_v_end=0.0, range_eta_30_40=math.nan, range_e_30_40=math.nan,
                         liquefied="yes" if r["liquefied"] else "no"))
    # uniqueness at each p0
    du_e = []
    du_eta = []
    for p0 in P0S:
        a, b = runs[(p0, 0.70)], runs[(p0, 1.00)]
        if a["failed"] or b["failed"] or a["eps_a"][-1] < 0.4 - 1e-9 or b["eps_a"][-1] < 0.4 - 1e-9:
            du_e.append(math.nan)
            du_eta.append(math.nan)
            continue
        du_e.append(abs(a["e"][-1] - b["e"][-1]))
        du_eta.append(abs(a["q"][-1] / a["p"][-1] - b["q"][-1] / b["p"][-1]))
    # loose / dense behaviour
    loose_ok = 0
    dense_ok = 0
    loose_peak = []
    dense_drop = []
    for p0 in P0S:
        r = runs[(p0, 1.00)]
        if r["eps_a"].size:
            eta = r["q"] / r["p"]
            pk = float(eta.max() - eta[-1])
            loose_peak.append(pk)
            if r["eps_v"][-1] > 0 and pk <= 0.02 and not r["failed"]:
                loose_ok += 1
        r = runs[(p0, 0.70)]
        if r["eps_a"].size:
            eta = r["q"] / r["p"]
            dr = float(eta.max() - eta[-1])
            dense_drop.append(dr)
            if dr >= 0.05 and r["eps_v"][-1] < 0 and not r["failed"]:
                dense_ok += 1
    # e - ln p line
    resid = math.nan
    lam = gam = math.nan
    if len(ends) >= 3:
        e_end = np.array([x[0] for x in ends])
        lp = np.log(np.array([x[1] for x in ends]) / 1e3)
        A = np.vstack([np.ones_like(lp), -lp]).T
        (gam, lam), *_ = np.linalg.lstsq(A, e_end, rcond=None)
        resid = float(np.max(np.abs(A @ np.array([gam, lam]) - e_end)))
    n_liq = sum(1 for r in und.values() if r["liquefied"])
    n_fail = sum(1 for r in runs.values() if r["failed"])

    def nmax(x):
        x = np.array(x, dtype=float)
        return float(np.nanmax(x)) if np.isfinite(x).any() else math.nan

    summary = dict(
        tag=tag, mech=law.mech, p1=law.p1, p2=law.p2, orientations=law.orientations,
        kn_over_r_g=law.kn_over_r_g, kt_over_kn=law.kt_over_kn, phi_g=law.phi_g,
        drained_failed=n_fail,
        max_range_eta_30_40=nmax(stat_eta), max_range_eta_30_40_median11=nmax(stat_eta_med),
        max_range_e_30_40=nmax(stat_e),
        n_stationary=int(sum(1 for a, b in zip(stat_eta, stat_e, strict=True)
                             if a <= 0.02 and b <= 0.005)),
        n_stationary_e=int(sum(1 for b in stat_e if b <= 0.005)),
        max_unique_de=nmax(du_e), max_unique_deta=nmax(du_eta),
        loose_ok=loose_ok, max_loose_peak=nmax(loose_peak),
        dense_ok=dense_ok, min_dense_drop=float(np.nanmin(dense_drop)) if dense_drop else math.nan,
        csl_gamma=float(gam), csl_lambda=float(lam), csl_max_resid=resid,
        undrained_liquefied=n_liq, wall_s=round(wall, 1))
    with open(out / f"runs_{tag}.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        for row in rows:
            w.writerow({k: (f"{v:.5g}" if isinstance(v, float) else v) for k, v in row.items()})
    if plot:
        _plot(tag, law, runs, und, ends, (gam, lam), out)
    return summary


def _plot(tag, law, runs, und, ends, line, out):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 3, figsize=(15, 4.5))
    cols = {50e3: "tab:blue", 100e3: "tab:orange", 200e3: "tab:green", 400e3: "tab:red"}
    styles = {0.70: "-", 0.85: "--", 1.00: ":"}
    for (p0, e0), r in runs.items():
        if not r["eps_a"].size:
            continue
        lab = f"{p0 / 1e3:.0f} kPa, e0 {e0:.2f}"
        ax[0].plot(100 * r["eps_a"], r["q"] / r["p"], styles[e0], color=cols[p0], lw=1, label=lab)
        ax[1].plot(100 * r["eps_a"], r["e"], styles[e0], color=cols[p0], lw=1)
    for r in und.values():
        ax[2].plot(r["p"] / 1e3, r["e"], "-", color="grey", lw=0.8)
    for e, p in ends:
        ax[2].plot(p / 1e3, e, "ko", ms=4)
    if np.isfinite(line[0]):
        pp = np.geomspace(5, 1000, 50)
        ax[2].plot(pp, line[0] - line[1] * np.log(pp), "r-", lw=1, label="fitted line")
    ax[2].set_xscale("log")
    ax[0].set_xlabel("axial strain (%)")
    ax[0].set_ylabel("q/p")
    ax[1].set_xlabel("axial strain (%)")
    ax[1].set_ylabel("void ratio e")
    ax[2].set_xlabel("p (kPa)")
    ax[2].set_ylabel("e")
    ax[2].set_title("end states (drained: dots; undrained paths grey)")
    ax[0].legend(fontsize=6, ncol=2)
    for a in ax[:2]:
        a.axvspan(30, 40, color="0.9")
    fig.suptitle(f"{tag}: mech={law.mech} p1={law.p1:g} p2={law.p2:g}, {law.orientations}, "
                 f"kn/r_g={law.kn_over_r_g:.3g} Pa, kt/kn={law.kt_over_kn:.3g}, "
                 f"phi_g={law.phi_g:.4g}")
    fig.tight_layout()
    fig.savefig(out / f"curves_{tag}.png", dpi=110)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--set", default="axisym:16x16+sym", help="orientation set")
    ap.add_argument("--out", default="prototypes/critical_state/results")
    ap.add_argument("--only", default="", help="comma-separated tags")
    ap.add_argument("--law", default="", help='JSON dict of Law overrides, e.g. {"phi_g": 30}')
    ap.add_argument("--mech", default="", help="one extra case: tag,mech,p1,p2")
    ap.add_argument("--csv", default="criteria.csv")
    ap.add_argument("--da", type=float, default=1e-3, help="axial increment beyond 2 %%")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    over = json.loads(args.law) if args.law else {}
    cases = list(MECHANISMS)
    if args.mech:
        t, m, a, b = args.mech.split(",")
        cases = [(t, m, float(a), float(b))]
    elif args.only:
        keep = args.only.split(",")
        cases = [c for c in cases if c[0] in keep]
    summaries = []
    for tag, mech, p1, p2 in cases:
        law = Law(mech=mech, p1=p1, p2=p2, orientations=args.set, **over).build()
        s = evaluate(tag, law, out, da=args.da)
        summaries.append(s)
        print(json.dumps(s), flush=True)
    path = out / args.csv
    new = not path.exists()
    with open(path, "a", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(summaries[0]))
        if new:
            w.writeheader()
        for s in summaries:
            w.writerow({k: (f"{v:.5g}" if isinstance(v, float) else v)
                        for k, v in s.items()})


if __name__ == "__main__":
    main()
