"""The criteria of the volumetric mechanism, measured with the package's drivers.

Run it (host Python with NumPy, Numba, SciPy, matplotlib; about 6-7 min, ``--quick`` about
1 min)::

    python demos/volumetric_criteria.py                       # the shipped KFS file
    python demos/volumetric_criteria.py --params my.toml --out results/crit --quick

Every run below is a material point driven by the package: the calibration's runner
(:func:`h3d_fenicsx.point.calibrate.runs.simulate`, which starts each test from the model
e0 whose void ratio after consolidation is the given one, and uses the axisymmetric fast
path for ``axisym:`` sets and the general path otherwise), the stress-controlled
oedometer (:func:`h3d_fenicsx.point.oedometer.oedometric_sigma_v`, through the same
runner) and the staged programmes (:mod:`h3d_fenicsx.point.paths`) for the cycles. Void
ratios e0 are those after isotropic consolidation to p0, as in the laboratory files.
Strains of the drained and undrained runs are the model's logarithmic ones, except where
laboratory readings are compared (engineering strains, as the calibration does).

From top to bottom:

1. **oedometer** (OE1, OE4, OE8, OE12): Δe from 25 to 400 kPa on first loading, model
   over laboratory (0.8-1.2), and the fraction recovered on unloading to 25 kPa (within
   0.1 of the laboratory's); with the fit's set ``axisym:16x16+sym`` and the file's set;
2. **critical state line**: drained runs to 60 % at e0 0.95 and 0.75, p0 50, 100, 200,
   400 kPa; a line e = a - λ ln p through their end states; e_c(100) - e_c(400) = λ ln 4
   >= 0.025; the laboratory end states of TMD2 and TMD4 for comparison;
3. **drop grid**: drained, e0 0.70 to 1.00 step 0.05, p0 50/100/200/400 kPa, to 40 % in
   uniform increments of 1e-3 (every recorded step is a whole increment, so a cut-back
   inside a step does not hide a drop); the largest fall of q over any 1e-3 of axial
   strain, in % of q before it (<= 3 %), with the file's set and the default set; from
   the same runs the range of e over 30-40 % for e0 >= 0.80 (<= 0.01);
4. **the ten training tests**: mean |q error| / peak (<= 7 %) and mean |eps_v error|
   (<= 0.6 %) at eps_a = 1, 2, 5, 10, 15, 20 % (the calibration report's errors), with
   ``axisym:16x16+sym`` and with the file's set;
5. **undrained** from 200 kPa: e0 1.00 liquefies (p < 0.1 p0 within 15 %), e0 0.75
   dilates (p > p0 at 5 %);
6. **reported only**: undrained cycles q = ±30 and ±45 kPa from p0 = 100 kPa, e0 0.80
   and 0.90, up to 100 cycles (``--quick``: 10): cycles until p < 0.2 p0 (with the fit's
   set, axisymmetric path).

Writes into ``--out`` (default ``demos/report/volumetric/``): ``criteria.json`` (every
measure, every run's summary), ``criteria.csv`` (the table), ``drop_grid.csv``,
``csl_end_states.csv``, ``oedometer.png`` (e-ln sigma_v with the laboratory points),
``csl.png`` (e-ln p of the end states, the line, TMD2/TMD4), ``shear.png`` (q/p and e
to 60 %), ``cycles.png``. ``--quick`` runs a subset (``quick`` is true in the JSON): the
oedometer and the CSL (100 and 400 kPa) with the file's set only, the drop grid at e0 0.75
and 0.95, 50 and 200 kPa (default set: e0 0.95, 200 kPa), the ten tests with the fit's set,
undrained with the file's set, 10 cycles.
Signs as in the laboratory: compression positive.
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

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from h3d_fenicsx.law.parameters import H3DParameters  # noqa: E402
from h3d_fenicsx.point import calibrate as cal  # noqa: E402
from h3d_fenicsx.point import labdata, paths  # noqa: E402
from h3d_fenicsx.point.calibrate.runs import RunSpec, model_e0, simulate  # noqa: E402
from h3d_fenicsx.point.driver import DriverError, DriverOptions  # noqa: E402
from h3d_fenicsx.point.oedometer import branch_changes  # noqa: E402

SHIPPED = REPO / "h3d_fenicsx" / "data" / "karlsruhe-fine-sand.toml"
DATA = Path("/work/shared/data/karlsruhe-fine-sand")
OUT = REPO / "demos" / "report" / "volumetric"
FIT_SET = "axisym:16x16+sym"  # the calibration's set
OE = ("OE1", "OE4", "OE8", "OE12")
TMD = ("TMD2", "TMD4", "TMD7", "TMD9", "TMD12", "TMD14", "TMD17", "TMD19", "TMD22", "TMD24")
P0S = (50e3, 100e3, 200e3, 400e3)


# -- runs ----------------------------------------------------------------------------------


def triaxial(pd: dict, oset: str, kind: str, e_lab: float, p0: float, eps_max: float,
             d_eps: float = 1e-3, fine: bool = True) -> dict:
    """One drained/undrained run from e_lab after consolidation to p0 (calibration runner).

    ``fine``: increments of 2e-4 up to 2 %, then ``d_eps`` (the calibration's schedule);
    otherwise ``d_eps`` throughout (the drop grid).
    """
    e_start, d0 = (0.02, 2e-4) if fine else (0.0, d_eps)
    spec = RunSpec(f"{kind} e0 {e_lab:.2f} p0 {p0 / 1e3:g} kPa", kind, p0, e_lab, eps_max, 0.0,
                   d_eps, d0, e_start, oset, oset.startswith("axisym"))
    r = simulate(spec, pd)
    if r.get("error"):
        raise RuntimeError(f"{spec.name} ({oset}): {r['error']}")
    r["complete"] = (not r["failed"]) and float(r["eps_a"][-1]) > eps_max - 1e-9
    return r


def max_drop(eps_a, q, window: float = 1e-3) -> float:
    """Largest fall of q over any ``window`` of axial strain, in % of q before it."""
    best, j, n = 0.0, 0, len(q)
    for i in range(n):
        while j < n and eps_a[j] - eps_a[i] <= window + 1e-12:
            j += 1
        if q[i] > 0.0:
            best = max(best, 100.0 * (q[i] - float(np.min(q[i:j]))) / q[i])
    return best


def e_range(r: dict, lo: float = 0.30, hi: float = 0.40) -> float:
    ea, e = r["eps_a"], r["e"]
    keep = (ea >= lo - 1e-9) & (ea <= hi + 1e-9)
    return float(np.ptp(e[keep])) if np.count_nonzero(keep) > 1 else math.nan


# -- the parts -----------------------------------------------------------------------------


def part_oedometer(pd: dict, sets, data: Path) -> dict:
    opts = cal.ObjectiveOptions()
    out = {}
    for oset in sets:
        rows = []
        for name in OE:
            test = labdata.read_test(data / "oedometer" / f"{name}.dat", fmt="kfs-oedometer")
            tg = cal.prepare_target(test, opts)
            r = simulate(cal.run_spec(tg, opts, cal.FitSettings(orientations=oset)), pd)
            if r.get("error"):
                raise RuntimeError(f"{name} ({oset}): {r['error']}")
            lab = branch_changes(test.sigma_v / 1e3, test.e, test.branch, 25.0, 400.0)
            mod = branch_changes(r["sigma_v"] / 1e3, r["e"], np.rint(r["branch"]), 25.0, 400.0)
            err = dict(de_load_ratio=mod[0] / lab[0], recovered_model=mod[2],
                       recovered_lab=lab[2])
            rows.append(dict(test=name, e25=float(test.e0), de_lab=lab[0], de_model=mod[0],
                             de_ratio=mod[0] / lab[0], rec_lab=lab[2], rec_model=mod[2],
                             failed=r["failed"],
                             curve=dict(sigma_v_kpa=r["sigma_v"] / 1e3, e=r["e"],
                                        branch=r["branch"]),
                             lab=dict(sigma_v_kpa=test.sigma_v / 1e3, e=test.e)))
            print(f"  oedometer {name} [{oset}]: de model/lab {err['de_load_ratio']:.3f}, "
                  f"recovered {err['recovered_model']:.3f} (lab {err['recovered_lab']:.3f})",
                  flush=True)
        out[oset] = rows
    return out


def part_csl(pd: dict, oset: str, e0s, p0s) -> dict:
    rows = []
    for e0 in e0s:
        for p0 in p0s:
            r = triaxial(pd, oset, "drained", e0, p0, 0.60)
            rows.append(dict(e0=e0, p0=p0, complete=r["complete"], failed=r["failed"],
                             e_end=float(r["e"][-1]),
                             p_end=float(r["p"][-1]), q_end=float(r["q"][-1]),
                             range_30_40=e_range(r), run=r))
            print(f"  CSL run e0 {e0:.2f} p0 {p0 / 1e3:g} kPa [{oset}]: e {r['e'][-1]:.4f} at "
                  f"p {r['p'][-1] / 1e3:.1f} kPa{'' if r['complete'] else ' (INCOMPLETE)'}",
                  flush=True)
    good = [r for r in rows if r["complete"]]
    lam = a = resid = math.nan
    if len(good) >= 2:
        x = np.log([r["p_end"] for r in good])
        y = np.array([r["e_end"] for r in good])
        slope, a = np.polyfit(x, y, 1)
        lam, resid = -float(slope), float(np.max(np.abs(y - (a + slope * x))))
    return dict(set=oset, rows=rows, lam=lam, a=float(a), dec=lam * math.log(4.0),
                resid=resid, n_complete=len(good))


def part_grid(pd: dict, oset: str, e0s, p0s) -> list[dict]:
    rows = []
    for e0 in e0s:
        for p0 in p0s:
            t0 = time.perf_counter()
            r = triaxial(pd, oset, "drained", e0, p0, 0.40, fine=False)
            rows.append(dict(set=oset, e0=e0, p0=p0, complete=r["complete"], failed=r["failed"],
                             end=float(r["eps_a"][-1]), drop=max_drop(r["eps_a"], r["q"]),
                             range_30_40=e_range(r), wall_s=time.perf_counter() - t0))
            w = rows[-1]
            print(f"  drop e0 {e0:.2f} p0 {p0 / 1e3:g} kPa [{oset}]: {w['drop']:.2f} %, e range "
                  f"30-40 % {w['range_30_40']:.4f}{'' if w['complete'] else ' (INCOMPLETE)'} "
                  f"({w['wall_s']:.1f} s)", flush=True)
    return rows


def part_training(pd: dict, sets, data: Path) -> dict:
    opts = cal.ObjectiveOptions()
    out = {}
    for oset in sets:
        rows = []
        for name in TMD:
            test = labdata.read_test(data / f"{name}.dat")
            tg = cal.prepare_target(test, opts)
            r = simulate(cal.run_spec(tg, opts, cal.FitSettings(orientations=oset)), pd)
            if r.get("error"):
                raise RuntimeError(f"{name} ({oset}): {r['error']}")
            err = cal.test_errors(tg, cal.model_curve(r, "engineering"))
            rows.append(dict(test=name, e0=float(test.e0), p0=float(test.p0),
                             q_err=err["mean_err_q"], ev_err=err["mean_err_ev"],
                             failed=r["failed"]))
        q = float(np.mean([r["q_err"] for r in rows]))
        ev = float(np.mean([r["ev_err"] for r in rows]))
        print(f"  ten tests [{oset}]: q error {100 * q:.2f} % of the peak, eps_v {100 * ev:.3f} %",
              flush=True)
        out[oset] = dict(q_err=q, ev_err=ev, rows=rows)
    return out


def part_undrained(pd: dict, oset: str) -> dict:
    loose = triaxial(pd, oset, "undrained", 1.00, 200e3, 0.15)
    below = np.flatnonzero(loose["p"] < 0.1 * 200e3)
    liq = float(loose["eps_a"][below[0]]) if below.size else math.nan
    dense = triaxial(pd, oset, "undrained", 0.75, 200e3, 0.05)
    ratio = float(np.interp(0.05, dense["eps_a"], dense["p"]) / 200e3) if dense["complete"] \
        else math.nan
    print(f"  undrained [{oset}]: e0 1.00 p < 0.1 p0 at eps_a {100 * liq:.2f} %; e0 0.75 p/p0 "
          f"at 5 % {ratio:.3f}", flush=True)
    return dict(set=oset, liquefied_at=liq, p_over_p0_at_5=ratio,
                loose_p_min_kpa=float(np.min(loose["p"]) / 1e3))


def part_cycles(pd: dict, oset: str, cases, n_cycles: int, d_eps: float = 5e-5) -> list[dict]:
    params = H3DParameters.from_dict(pd).with_overrides(orientations=oset)
    opt = DriverOptions(axisymmetric=oset.startswith("axisym"), stop_on_failure=True)
    rows = []
    for e0, amp in cases:
        p0 = 100e3
        spec = RunSpec("cyclic", "drained", p0, e0, 0.0, 0.0, 1e-3, 1e-3, 0.0, oset,
                       opt.axisymmetric)
        e0m, material, iso = model_e0(params, spec, opt)
        state, strain = iso.state, iso.end_strain
        p_end, reason, n_liq, n_lost = [], "", None, None
        t0 = time.perf_counter()
        for c in range(1, n_cycles + 1):
            stages = paths.cyclic_stages(1, drained=False, q_max=amp, q_min=-amp, d_eps=d_eps)
            try:
                res = paths.run_programme(material, stages, options=opt, state=state,
                                          strain=strain)
            except DriverError as exc:  # the q limit cannot be reached: the load is lost
                reason, n_lost = f"cycle {c}: {exc}", c
                break
            if "failed" in res.meta:
                reason, n_lost = f"cycle {c}: {res.meta['failed']}", c
                break
            state, strain = res.state, res.end_strain
            p_end.append(float(np.min(res.p)))
            if p_end[-1] < 0.2 * p0:
                n_liq = c
                break
        rows.append(dict(e0=e0, q_amp_kpa=amp / 1e3, cycles_to_0p2=n_liq, lost_in_cycle=n_lost,
                         cycles_run=len(p_end),
                         p_min_last_kpa=p_end[-1] / 1e3 if p_end else math.nan,
                         p_min_per_cycle_kpa=[v / 1e3 for v in p_end], stop=reason,
                         wall_s=time.perf_counter() - t0))
        print(f"  cycles e0 {e0:.2f} q ±{amp / 1e3:g} kPa [{oset}]: "
              + (f"p < 0.2 p0 in cycle {n_liq}" if n_liq else
                 f"not in {len(p_end)} cycles (lowest p in the last {p_end[-1] / 1e3:.1f} kPa)"
                 if p_end else "no cycle") + (f"; {reason}" if reason else "")
              + f" ({rows[-1]['wall_s']:.0f} s)", flush=True)
    return rows


# -- table, outputs ------------------------------------------------------------------------


def criteria_table(res: dict) -> list[dict]:
    """One row per criterion: name, value (text), bound (text), met (True/False/None)."""
    rows = []

    def add(name, value, bound, met):
        rows.append(dict(criterion=name, value=value, bound=bound,
                         met=None if met is None else bool(met)))

    for oset, oed in res["oedometer"].items():
        for r in oed:
            add(f"oedometer {r['test']} Δe25-400 model/lab [{oset}]", f"{r['de_ratio']:.3f}",
                "0.8-1.2", 0.8 <= r["de_ratio"] <= 1.2)
            add(f"oedometer {r['test']} recovered fraction [{oset}]",
                f"{r['rec_model']:.3f} (lab {r['rec_lab']:.3f})",
                f"{r['rec_lab'] - 0.1:.3f}-{r['rec_lab'] + 0.1:.3f}",
                abs(r["rec_model"] - r["rec_lab"]) <= 0.1)
    for c in res["csl"]:
        add(f"CSL e_c(100)-e_c(400) [{c['set']}]",
            f"{c['dec']:.4f} (λ {c['lam']:.4f}, {c['n_complete']} of {len(c['rows'])} runs)",
            ">= 0.025", c["dec"] >= 0.025)
    for oset, g in res["grid"].items():
        ok = [r for r in g if r["complete"]]
        worst = max(g, key=lambda r: r["drop"])
        over = sum(r["drop"] > 3.0 for r in g)
        add(f"drop grid max q drop per 1e-3, % [{oset}]",
            f"{worst['drop']:.2f} (e0 {worst['e0']:.2f}, {worst['p0'] / 1e3:g} kPa; {over} of "
            f"{len(g)} runs over 3 %; {len(g) - len(ok)} incomplete)", "<= 3",
            worst["drop"] <= 3.0 and len(ok) == len(g))
        loose = [r for r in g if r["e0"] >= 0.80 - 1e-9 and math.isfinite(r["range_30_40"])]
        if loose:
            w = max(loose, key=lambda r: r["range_30_40"])
            add(f"range of e over 30-40 %, e0 >= 0.80 [{oset}]",
                f"{w['range_30_40']:.4f} (e0 {w['e0']:.2f}, {w['p0'] / 1e3:g} kPa)", "<= 0.01",
                w["range_30_40"] <= 0.01)
    for oset, t in res["training"].items():
        add(f"ten tests mean q error, % of peak [{oset}]", f"{100 * t['q_err']:.2f}", "<= 7",
            t["q_err"] <= 0.07)
        add(f"ten tests mean eps_v error, % [{oset}]", f"{100 * t['ev_err']:.3f}", "<= 0.6",
            t["ev_err"] <= 0.006)
    for u in res["undrained"]:
        add(f"undrained e0 1.00, 200 kPa: eps_a at p < 0.1 p0 [{u['set']}]",
            f"{100 * u['liquefied_at']:.2f} %" if math.isfinite(u["liquefied_at"]) else
            f"not reached (p min {u['loose_p_min_kpa']:.1f} kPa)", "<= 15 %",
            math.isfinite(u["liquefied_at"]) and u["liquefied_at"] <= 0.15)
        add(f"undrained e0 0.75, 200 kPa: p/p0 at 5 % [{u['set']}]",
            f"{u['p_over_p0_at_5']:.3f}", "> 1", u["p_over_p0_at_5"] > 1.0)
    for c in res["cycles"]:
        add(f"cycles e0 {c['e0']:.2f} q ±{c['q_amp_kpa']:g} kPa: cycles to p < 0.2 p0 "
            f"[{res['cycles_set']}]",
            str(c["cycles_to_0p2"]) if c["cycles_to_0p2"] else
            f"q limit not reached in cycle {c['lost_in_cycle']} (p min before "
            f"{c['p_min_last_kpa']:.1f} kPa)" if c["lost_in_cycle"] else
            f"> {c['cycles_run']} (p min {c['p_min_last_kpa']:.1f} kPa)", "reported", None)
    return rows


def _mark(met) -> str:
    return "-" if met is None else ("yes" if met else "NO")


def write_outputs(res: dict, table: list[dict], out: Path) -> None:
    with (out / "criteria.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["criterion", "value", "bound", "met"])
        for r in table:
            w.writerow([r["criterion"], r["value"], r["bound"], _mark(r["met"])])
    with (out / "drop_grid.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["set", "e0", "p0_kPa", "complete", "end_eps_a", "max_drop_pct",
                    "e_range_30_40", "wall_s"])
        for g in res["grid"].values():
            for r in g:
                w.writerow([r["set"], f"{r['e0']:.2f}", f"{r['p0'] / 1e3:g}", r["complete"],
                            f"{r['end']:.4f}", f"{r['drop']:.4f}", f"{r['range_30_40']:.5f}",
                            f"{r['wall_s']:.2f}"])
    with (out / "csl_end_states.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["source", "set", "e0", "p0_kPa", "p_end_kPa", "q_end_kPa", "e_end"])
        for c in res["csl"]:
            for r in c["rows"]:
                w.writerow(["model", c["set"], f"{r['e0']:.2f}", f"{r['p0'] / 1e3:g}",
                            f"{r['p_end'] / 1e3:.3f}", f"{r['q_end'] / 1e3:.3f}",
                            f"{r['e_end']:.5f}"])
        for t in res["lab_end_states"]:
            w.writerow(["laboratory", "", f"{t['e0']:.4f}", f"{t['p0_kpa']:.1f}",
                        f"{t['p_end_kpa']:.1f}", "", f"{t['e_end']:.5f}"])

    def strip(x):
        if isinstance(x, dict):
            return {k: strip(v) for k, v in x.items() if k not in ("run", "curve", "lab")}
        if isinstance(x, list):
            return [strip(v) for v in x]
        if isinstance(x, np.ndarray):
            return x.tolist()
        if isinstance(x, float) and not math.isfinite(x):
            return None
        return x

    (out / "criteria.json").write_text(json.dumps(dict(table=table, **strip(res)), indent=1,
                                                  default=float))


def figures(res: dict, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    # e - ln sigma_v, model lines (the file's set solid, the fit's dashed) and lab points
    fig, ax = plt.subplots(figsize=(7, 5))
    sets = list(res["oedometer"])
    for i, name in enumerate(OE):
        color = f"C{i}"
        for j, oset in enumerate(sets):
            r = res["oedometer"][oset][i]
            c = r["curve"]
            keep = c["branch"] > 0
            ax.semilogx(c["sigma_v_kpa"][keep], c["e"][keep], "-" if j == 0 else "--",
                        color=color, lw=1.2 if j == 0 else 0.8,
                        label=f"{name} model [{oset}]" if i == 0 or j == 0 else None)
        lab = res["oedometer"][sets[0]][i]["lab"]
        keep = lab["sigma_v_kpa"] >= 25.0 - 1e-9
        ax.semilogx(lab["sigma_v_kpa"][keep], lab["e"][keep], "o", ms=3, mfc="none",
                    color=color, label=f"{name} laboratory")
    ax.set(xlabel="vertical stress sigma_v (kPa)", ylabel="void ratio e",
           title="oedometer: model (lines) and laboratory (circles)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=6, ncol=2)
    fig.tight_layout()
    fig.savefig(out / "oedometer.png", dpi=110)
    plt.close(fig)

    # e - ln p of the end states, the line, the laboratory's TMD2/TMD4 end states
    fig, ax = plt.subplots(figsize=(6.5, 5))
    for k, c in enumerate(res["csl"]):
        good = [r for r in c["rows"] if r["complete"]]
        for e0, mk in ((0.95, "s"), (0.75, "^")):
            pts = [r for r in good if abs(r["e0"] - e0) < 1e-9]
            ax.semilogx([r["p_end"] / 1e3 for r in pts], [r["e_end"] for r in pts], mk,
                        color=f"C{k}", label=f"end state at 60 %, e0 {e0} [{c['set']}]")
        if math.isfinite(c["lam"]):
            pp = np.geomspace(40e3, 1.5e6, 50)
            ax.semilogx(pp / 1e3, c["a"] - c["lam"] * np.log(pp), "-", color=f"C{k}", lw=0.8,
                        label=f"e = a - {c['lam']:.4f} ln p [{c['set']}]")
    lab = res["lab_end_states"]
    ax.semilogx([t["p_end_kpa"] for t in lab], [t["e_end"] for t in lab], "ko", mfc="none",
                label="laboratory end states " + ", ".join(t["test"] for t in lab))
    if len(lab) == 2:
        x = np.log([t["p_end_kpa"] for t in lab])
        y = [t["e_end"] for t in lab]
        s = (y[1] - y[0]) / (x[1] - x[0])
        pp = np.geomspace(40, 1500, 50)
        ax.semilogx(pp, y[0] + s * (np.log(pp) - x[0]), "k:", lw=0.8,
                    label=f"laboratory line, λ {-s:.4f}")
    ax.set(xlabel="mean stress p (kPa)", ylabel="void ratio e", title="critical state line")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(out / "csl.png", dpi=110)
    plt.close(fig)

    # q/p and e to 60 % (the file's set, loose and dense, 100 and 400 kPa)
    c = res["csl"][0]
    fig, ax = plt.subplots(1, 2, figsize=(12, 4.5))
    for r in c["rows"]:
        if r["p0"] not in (100e3, 400e3):
            continue
        run = r["run"]
        lbl = f"e0 {r['e0']:.2f}, {r['p0'] / 1e3:g} kPa"
        ls = "-" if r["e0"] > 0.85 else "--"
        ax[0].plot(100 * run["eps_a"], run["q"] / run["p"], ls, lw=1, label=lbl)
        ax[1].plot(100 * run["eps_a"], run["e"], ls, lw=1, label=lbl)
    ax[0].set(xlabel="axial strain (%, log)", ylabel="q / p", title=f"drained [{c['set']}]")
    ax[1].set(xlabel="axial strain (%, log)", ylabel="void ratio e")
    for a in ax:
        a.grid(alpha=0.3)
        a.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "shear.png", dpi=110)
    plt.close(fig)

    if res["cycles"]:
        fig, ax = plt.subplots(figsize=(6.5, 4.5))
        for c in res["cycles"]:
            v = c["p_min_per_cycle_kpa"]
            ax.plot(range(1, len(v) + 1), v, "o-", ms=2,
                    label=f"e0 {c['e0']:.2f}, q ±{c['q_amp_kpa']:g} kPa")
        ax.axhline(20.0, color="k", lw=0.6, ls=":")
        ax.set(xlabel="cycle", ylabel="lowest p in the cycle (kPa)",
               title=f"undrained cycles from 100 kPa [{res['cycles_set']}]", ylim=(0, 105))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(out / "cycles.png", dpi=110)
        plt.close(fig)


# -- main ----------------------------------------------------------------------------------


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--params", type=Path, default=SHIPPED, help="the parameter file (TOML)")
    ap.add_argument("--data", type=Path, default=DATA,
                    help="folder of TMD*.dat with oedometer/OE*.dat")
    ap.add_argument("--out", type=Path, default=OUT, help="output folder")
    ap.add_argument("--quick", action="store_true",
                    help="a subset of each part (about 1 min), listed in the module docstring")
    args = ap.parse_args(argv)
    try:
        params = H3DParameters.from_toml(args.params)
    except (OSError, ValueError) as exc:
        print(f"error: --params {args.params}: {exc}".splitlines()[0])
        return 2
    if params.volumetric == "none":
        print(f"error: --params {args.params}: volumetric = 'none'; the criteria are for a file "
              "with volumetric = 'rearrangement'")
        return 2
    missing = [f for f in [*(args.data / f"{n}.dat" for n in TMD),
                           *(args.data / "oedometer" / f"{n}.dat" for n in OE)] if not f.is_file()]
    if missing:
        print(f"error: --data {args.data}: {missing[0]} is missing (need TMD*.dat and "
              "oedometer/OE*.dat)")
        return 2
    try:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / ".probe").write_text("")
        (args.out / ".probe").unlink()
    except OSError as exc:
        print(f"error: --out {args.out}: cannot write there ({exc.strerror})")
        return 2
    pd = params.to_dict()
    file_set = params.orientations
    q = args.quick
    walls, res = {}, {}
    t_all = time.perf_counter()

    def timed(name, fn, *a):
        t0 = time.perf_counter()
        print(f"{name} ...", flush=True)
        v = fn(*a)
        walls[name] = time.perf_counter() - t0
        print(f"{name}: {walls[name]:.0f} s", flush=True)
        return v

    res["oedometer"] = timed("oedometer", part_oedometer, pd,
                             [file_set] if q else [file_set, FIT_SET], args.data)
    p_csl = (100e3, 400e3) if q else P0S
    res["csl"] = [timed(f"csl {s}", part_csl, pd, s, (0.95, 0.75), p_csl)
                  for s in ([file_set] if q else [file_set, FIT_SET])]
    res["lab_end_states"] = []
    for name in ("TMD2", "TMD4"):
        t = labdata.read_test(args.data / f"{name}.dat")
        res["lab_end_states"].append(dict(test=name, e0=float(t.e0), p0_kpa=float(t.p0) / 1e3,
                                          p_end_kpa=float(t.p[-1]) / 1e3,
                                          e_end=float(t.e[-1])))
    grid_e0 = (0.75, 0.95) if q else tuple(np.round(np.arange(0.70, 1.001, 0.05), 2))
    grid_p0 = (50e3, 200e3) if q else P0S
    res["grid"] = {s: timed(f"drop grid {s}", part_grid, pd, s, grid_e0 if s == file_set or not q
                            else (0.95,), grid_p0 if s == file_set or not q else (200e3,))
                   for s in (file_set, "default")}
    res["training"] = timed("ten tests", part_training, pd,
                            [FIT_SET] if q else [FIT_SET, file_set], args.data)
    res["undrained"] = [timed(f"undrained {s}", part_undrained, pd, s)
                        for s in ([file_set] if q else [file_set, FIT_SET])]
    res["cycles_set"] = FIT_SET
    cases = [(e0, a) for e0 in (0.80, 0.90) for a in (30e3, 45e3)]
    res["cycles"] = timed("cycles", part_cycles, pd, FIT_SET, cases, 10 if q else 100)
    walls["total"] = time.perf_counter() - t_all
    res["wall_s"] = walls
    res["params"] = str(args.params)
    res["quick"] = q
    table = criteria_table(res)
    write_outputs(res, table, args.out)
    figures(res, args.out)
    w = max(len(r["criterion"]) for r in table)
    print(f"\n{'criterion':{w}s} | value | bound | met")
    for r in table:
        print(f"{r['criterion']:{w}s} | {r['value']} | {r['bound']} | {_mark(r['met'])}")
    print("\nwall time: " + ", ".join(f"{k} {v:.0f} s" for k, v in walls.items()))
    print(f"wrote {args.out}/criteria.json, criteria.csv, drop_grid.csv, csl_end_states.csv, "
          "oedometer.png, csl.png, shear.png, cycles.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
