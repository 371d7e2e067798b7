"""The exploration table and figures from the fitted parameter sets (``results/fit_*.json``).

For each mechanism (``off`` = the shipped file as it is) runs the measures of
:mod:`measure` with its fitted set, writes ``results/table.csv``, ``results/table.md``,
``results/measures.json`` and the figures ``results/oedometer.png`` (e against ln
sigma_v, laboratory points), ``results/csl.png`` (e against ln p, end states at 60 %),
``results/shear.png`` (q and e against eps_a, loose 0.95 / 200 kPa to 40 %, both sets)
and ``results/lab_<tag>.png`` (the ten drained tests, model and laboratory).

    PYTHONPATH=. NUMBA_CACHE_DIR=.numba-cache nice -n 15 python3 prototypes/volumetric/table.py
"""

from __future__ import annotations

import csv
import json
import math
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from measure import (  # noqa: E402
    RESULTS,
    make_law,
    measure_csl,
    measure_drop,
    measure_lab,
    measure_oed,
    oed_tests,
    tmd_tests,
)

TAGS = ("off", "hertz", "rearr", "pren", "pren_s", "gradual", "gradual_s", "rearr_gradual",
        "candidate", "ship")
MECH_OF = {"candidate": "rearr+pren+gradual", "ship": "rearr+pren+gradual", "pren_s": "pren",
           "gradual_s": "gradual", "rearr_gradual": "rearr+gradual"}
#: The fit file of a tag when it is not ``fit_<tag>.json``.
FIT_FILE = {"candidate": "candidate2"}
#: Not fitted: a fitted set (None: the shipped file) plus fixed values: the shipped file plus
#: the mechanism's own parameter (for the mechanisms that do not act on the oedometer, whose
#: joint fit trades the triaxial tests away for it); rearr's fit with rho = 0.3; and the
#: recommendation, the candidate's fit with den_m fixed at 2/3 (fitted: 0.665, twice).
FIXED = {"pren_s": (None, {"cs_lam": 0.02}), "gradual_s": (None, {"rho": 0.3}),
         "rearr_gradual": ("rearr", {"rho": 0.3}), "ship": ("candidate", {"den_m": 2.0 / 3.0})}
FINE = "axisym:32x32+sym"
SHEAR_TAGS = ("off", "hertz", "rearr", "pren_s", "gradual_s", "ship")
FIT_KEYS = ("kn_over_r_g", "kt_over_kn", "phi_g", "gamma_t", "hz_ref", "hz_exp", "gam_v",
            "den_m", "cs_lam", "rho", "chi_v")


def law_kw(tag):
    if tag == "off":
        return {}
    if tag in FIXED:
        base, extra = FIXED[tag]
        return dict(law_kw(base) if base else {}, **extra)
    name = FIT_FILE.get(tag, tag)
    return json.loads((RESULTS / f"fit_{name}.json").read_text())["best"]["kw"]


def run(tag, oed, tmd):
    mech = MECH_OF.get(tag, tag)
    kw = law_kw(tag)
    law = make_law(mech, kw)
    o = measure_oed(law, oed)
    c = measure_csl(law)
    lab = measure_lab(law, tmd)
    d16 = measure_drop(law)
    d32 = measure_drop(make_law(mech, dict(kw, orientations=FINE)))
    return dict(tag=tag, mech=mech, kw=kw, oed=o, csl=c, lab=lab, d16=d16, d32=d32)


def _e_range(run, lo=0.30, hi=0.40):
    """Range of e over lo-hi axial strain (NaN if the run stopped before hi)."""
    ea = run["eps_a"]
    if ea.size == 0 or ea[-1] < hi - 1e-9:
        return math.nan
    sel = (ea >= lo - 1e-9) & (ea <= hi + 1e-9)
    return float(np.ptp(run["e"][sel]))


def summary(r):
    o, c, lab = r["oed"], r["csl"], r["lab"]
    ratio = [x["de_ratio"] for x in o]
    drec = [x["rec_model"] - x["rec_lab"] for x in o]
    return dict(
        mechanism=r["tag"] + ("" if r["tag"] == r["mech"] else f" ({r['mech']})"),
        de_ratio=" / ".join(f"{x:.2f}" for x in ratio),
        de_ok=all(0.8 <= x <= 1.2 for x in ratio),
        rec=" / ".join(f"{x['rec_model']:.2f}" for x in o),
        rec_ok=all(abs(x) <= 0.1 for x in drec),
        csl_dec=c["dec"], csl_ok=c["dec"] >= 0.025,
        csl_failed=sum(not x["ok"] for x in c["rows"]),
        e_range_30_40=max(_e_range(x["run"]) for x in c["rows"] if x["e0"] >= 0.8),
        drop_loose_16=r["d16"][0]["drop"], drop_max_16=max(x["drop"] for x in r["d16"]),
        drop_loose_32=r["d32"][0]["drop"], drop_max_32=max(x["drop"] for x in r["d32"]),
        drop_ok=max(x["drop"] for x in r["d32"]) <= 3.0,
        lab_q=float(np.mean([x["mean_q"] for x in lab])),
        lab_ev=float(np.mean([x["mean_ev"] for x in lab])),
        lab_ok=(np.mean([x["mean_q"] for x in lab]) <= 7.0
                and np.mean([x["mean_ev"] for x in lab]) <= 0.6),
        params=", ".join(f"{k}={v:.4g}" for k, v in r["kw"].items() if k in FIT_KEYS),
    )


def write_table(rows):
    with (RESULTS / "table.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.4g}" if isinstance(v, float) else v) for k, v in r.items()})

    def ok(b):
        return "yes" if b else "**no**"
    lines = ["| mechanism | de model/lab OE1/4/8/12 (0.8-1.2) "
             "| recovered OE1/4/8/12 (lab 0.15/0.22/0.34/0.40, +-0.1) "
             "| e_c(100)-e_c(400) (>= 0.025) "
             "| max q drop / 1e-3, % (<= 3): 0.95/200 kPa, max of 3, 32x32 [16x16] "
             "| lab q / eps_v, % (<= 7 / 0.6) | range of e 30-40 %, e0 0.95 (<= 0.01) |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(
            f"| {r['mechanism']} | {r['de_ratio']} ({ok(r['de_ok'])}) "
            f"| {r['rec']} ({ok(r['rec_ok'])}) "
            f"| {r['csl_dec']:.4f} ({ok(r['csl_ok'])}"
            + (f", {r['csl_failed']} runs failed" if r["csl_failed"] else "") + ") "
            f"| {r['drop_loose_32']:.2f}, {r['drop_max_32']:.2f} [{r['drop_loose_16']:.1f}, "
            f"{r['drop_max_16']:.1f}] ({ok(r['drop_ok'])}) "
            f"| {r['lab_q']:.2f} / {r['lab_ev']:.3f} ({ok(r['lab_ok'])}) "
            f"| {r['e_range_30_40']:.4f} |")
    lines += ["", "| mechanism | fitted parameters |", "|---|---|"]
    lines += [f"| {r['mechanism']} | {r['params'] or 'the shipped file'} |" for r in rows]
    (RESULTS / "table.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def plots(runs, oed, tmd):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    # e - ln sigma_v
    fig, axes = plt.subplots(4, 3, figsize=(17, 17), squeeze=False)
    for ax, r in zip(axes.flat, runs, strict=False):
        for i, o in enumerate(r["oed"]):
            t = oed[o["test"]]["test"]
            keep = t.sigma_v > 0
            ax.semilogx(t.sigma_v[keep] / 1e3, t.e[keep], "o", ms=3, mfc="none",
                        color=f"C{i}")
            cv = o["curve"]
            ax.semilogx(np.maximum(cv[1:, 0], 1.0) / 1e3, cv[1:, 2], "-", color=f"C{i}",
                        label=f"{o['test']} x{o['de_ratio']:.2f}, rec {o['rec_model']:.2f}")
        ax.set(xlim=(10, 500), title=r["tag"], xlabel="sigma_v (kPa)", ylabel="e")
        ax.axvline(25, color="0.7", ls=":")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle("oedometer: model (lines, from the lab e at 25 kPa, to 400 and back to 25 kPa)"
                 " and laboratory (circles)")
    fig.tight_layout()
    fig.savefig(RESULTS / "oedometer.png", dpi=90)
    plt.close(fig)
    # e - ln p end states
    fig, ax = plt.subplots(figsize=(8, 6))
    for i, r in enumerate(runs):
        c = r["csl"]
        ok = [x for x in c["rows"] if x["ok"]]
        p = np.array([x["p_end"] for x in ok])
        e = np.array([x["e_end"] for x in ok])
        ax.semilogx(p / 1e3, e, "o" if i % 2 == 0 else "s", color=f"C{i}", mfc="none",
                    label=f"{r['tag']}: e_c(100)-e_c(400) = {c['dec']:.4f}")
        if math.isfinite(c["lam"]):
            pp = np.geomspace(60e3, 900e3, 20)
            ax.semilogx(pp / 1e3, c["a"] - c["lam"] * np.log(pp), "-", color=f"C{i}", lw=0.8)
    ax.semilogx([182, 536], [0.968, 0.945], "k*", ms=10, label="lab end states TMD2, TMD4")
    ax.set(xlabel="p (kPa)", ylabel="e", title="end states at 60 % (drained, e0 0.95 and 0.75, "
           "50-400 kPa)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(RESULTS / "csl.png", dpi=90)
    plt.close(fig)
    # q and e vs eps_a, loose
    fig, axes = plt.subplots(2, 2, figsize=(13, 8))
    few = [r for r in runs if r["tag"] in SHEAR_TAGS]
    for j, key in enumerate(("d32", "d16")):
        for i, r in enumerate(few):
            x = r[key][0]["run"]
            axes[0, j].plot(100 * x["eps_a"], x["q"] / 1e3, color=f"C{i}", lw=0.8,
                            label=f"{r['tag']} (max drop {r[key][0]['drop']:.1f} %)")
            axes[1, j].plot(100 * x["eps_a"], x["e"], color=f"C{i}", lw=0.8)
        oset = FINE if key == "d32" else "axisym:16x16+sym"
        axes[0, j].set(title=f"drained e0 0.95, 200 kPa, {oset}",
                       ylabel="q (kPa)")
        axes[1, j].set(xlabel="eps_a (%)", ylabel="e")
        axes[0, j].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(RESULTS / "shear.png", dpi=90)
    plt.close(fig)
    # the ten lab tests for each mechanism
    for r in runs:
        fig, ax = plt.subplots(2, 5, figsize=(18, 7))
        for i, row in enumerate(r["lab"]):
            t, x = row["lab"], row["run"]
            a = ax.flat[i]
            ea = 100 * (1 - np.exp(-x["eps_a"]))
            a.plot(100 * t["eps_a"], t["q"] / 1e3, "k-", lw=1)
            a.plot(ea, x["q"] / 1e3, "r-", lw=1)
            b = a.twinx()
            b.plot(100 * t["eps_a"], 100 * t["eps_v"], "k--", lw=0.8)
            b.plot(ea, 100 * (1 - np.exp(-x["eps_v"])), "r--", lw=0.8)
            a.set_title(f"{t['name']} e0={t['e0']:.3f} p0={t['p0'] / 1e3:.0f}: "
                        f"{row['mean_q']:.1f} % / {row['mean_ev']:.2f} %", fontsize=8)
            a.set_xlim(0, 21)
        fig.suptitle(f"{r['tag']}: q (solid) and eps_v (dashed), lab black, model red")
        fig.tight_layout()
        fig.savefig(RESULTS / f"lab_{r['tag']}.png", dpi=80)
        plt.close(fig)


def main(argv=None):
    tags = [t for t in (sys.argv[1].split(",") if len(sys.argv) > 1 else TAGS)
            if t == "off" or t in FIXED or (RESULTS / f"fit_{FIT_FILE.get(t, t)}.json").exists()]
    oed, tmd = oed_tests(), tmd_tests()
    runs = []
    for tag in tags:
        print(f"running {tag} ...", flush=True)
        runs.append(run(tag, oed, tmd))
    rows = [summary(r) for r in runs]
    write_table(rows)
    (RESULTS / "measures.json").write_text(json.dumps(rows, indent=1, default=float))
    write_curves(runs)
    plots(runs, oed, tmd)


def write_curves(runs):
    """The model curves behind the figures, as CSV."""
    with (RESULTS / "oedometer_curves.csv").open("w") as f:
        f.write("mechanism,test,sigma_v_kPa,sigma_h_kPa,e,eps_a\n")
        for r in runs:
            for o in r["oed"]:
                for row in o["curve"]:
                    f.write(f"{r['tag']},{o['test']},{row[0] / 1e3:.6g},{row[1] / 1e3:.6g},"
                            f"{row[2]:.8f},{row[3]:.8g}\n")
    with (RESULTS / "csl_end_states.csv").open("w") as f:
        f.write("mechanism,e0,p0_kPa,completed,e_end,p_end_kPa,max_drop_pct\n")
        for r in runs:
            for x in r["csl"]["rows"]:
                f.write(f"{r['tag']},{x['e0']},{x['p0'] / 1e3:g},{int(x['ok'])},{x['e_end']:.6f},"
                        f"{x['p_end'] / 1e3:.5g},{x['drop']:.3f}\n")
    with (RESULTS / "shear_curves.csv").open("w") as f:
        f.write("mechanism,set,e0,p0_kPa,eps_a,q_kPa,p_kPa,e\n")
        for r in runs:
            for key, oset in (("d16", "axisym:16x16+sym"), ("d32", FINE)):
                for x in r[key][:1]:  # the loose case, e0 0.95 at 200 kPa
                    run = x["run"]
                    for i in range(len(run["eps_a"])):
                        f.write(f"{r['tag']},{oset},{x['e0']},{x['p0'] / 1e3:g},"
                                f"{run['eps_a'][i]:.6g},{run['q'][i] / 1e3:.6g},"
                                f"{run['p'][i] / 1e3:.6g},{run['e'][i]:.6f}\n")


if __name__ == "__main__":
    main()
