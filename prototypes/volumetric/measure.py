"""The issue's measures for one prototype law (mechanism + parameters).

* ``oed``: the four KFS oedometer tests (OE1, OE4, OE8, OE12) from the laboratory e at
  25 kPa: Delta e 25 -> 400 kPa model / laboratory, recovered fraction model and lab;
* ``csl``: e_c(100) - e_c(400) from e = a - lambda ln p fitted through the end states
  (60 %) of drained runs of loose (e0 0.95) and dense (e0 0.75) sand at 50, 100, 200,
  400 kPa;
* ``drop``: the largest fall of q over any 1e-3 of axial strain (% of q), drained to 40 %
  (e0 0.95 / 200 kPa, and e0 0.85 / 100 kPa, 0.75 / 400 kPa);
* ``lab``: the mean |q error| (% of each peak) and |eps_v error| (%) over the ten drained
  training tests at eps_a = 1, 2, 5, 10, 15, 20 % (engineering strains).

``python3 prototypes/volumetric/measure.py --mech off --what oed,drop`` (run from the
repository root, ``PYTHONPATH=.``); ``--law '{"hz_ref": 1e-3, ...}'`` sets parameters;
``--tag`` names the output rows in ``results/``.
"""

from __future__ import annotations

import argparse
import glob
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from point_vol import DriverFailure, Law, drained, max_drop, oedometer  # noqa: E402

from h3d_fenicsx.point import labdata  # noqa: E402
from h3d_fenicsx.point.oedometer import branch_changes  # noqa: E402

DATA = Path("/work/shared/data/karlsruhe-fine-sand")
OE = ("OE1", "OE4", "OE8", "OE12")
EPS = (0.01, 0.02, 0.05, 0.10, 0.15, 0.20)
RESULTS = HERE / "results"


def oed_tests():
    out = {}
    for n in OE:
        t = labdata.read_test(DATA / "oedometer" / f"{n}.dat", fmt="kfs-oedometer")
        de, _, rec = branch_changes(t.sigma_v / 1e3, t.e, t.branch)
        out[n] = dict(test=t, e25=t.e0, de_lab=de, rec_lab=rec)
    return out


def tmd_tests():
    tests = []
    for f in sorted(glob.glob(str(DATA / "TMD*.dat")), key=lambda s: int(Path(s).stem[3:])):
        t = labdata.read_test(f)
        i = labdata.monotonic_envelope(t.eps_a)
        tests.append(dict(name=t.name, e0=t.e0, p0=t.p0, eps_a=t.eps_a[i], q=t.q[i],
                          eps_v=t.eps_v[i], qpeak=float(np.max(t.q))))
    return tests


def measure_oed(law, tests=None):
    tests = tests or oed_tests()
    rows = []
    for n, d in tests.items():
        try:
            r = oedometer(law, d["e25"])
        except (DriverFailure, ValueError):  # collapse, or e0 outside eq. (20)
            r = dict(de_load=math.nan, recovered=math.nan, curve=np.zeros((1, 4)))
        rows.append(dict(test=n, e25=d["e25"], de_lab=d["de_lab"], de_model=r["de_load"],
                         de_ratio=r["de_load"] / d["de_lab"], rec_lab=d["rec_lab"],
                         rec_model=r["recovered"], curve=r["curve"]))
    return rows


def lab_errors(law, t, eps_max=0.235):
    r = drained(law, t["e0"], t["p0"], eps_max=eps_max)
    ea = 1.0 - np.exp(-r["eps_a"])
    ev = 1.0 - np.exp(-r["eps_v"])
    eq, ee = [], []
    for x in EPS:
        if t["eps_a"][-1] < x:
            continue
        if ea.size == 0 or ea[-1] < x:
            eq.append(100.0)
            ee.append(5.0)
            continue
        ql = np.interp(x, t["eps_a"], t["q"])
        vl = np.interp(x, t["eps_a"], t["eps_v"])
        eq.append(100.0 * (np.interp(x, ea, r["q"]) - ql) / t["qpeak"])
        ee.append(100.0 * (np.interp(x, ea, ev) - vl))
    return float(np.mean(np.abs(eq))), float(np.mean(np.abs(ee))), r


def measure_lab(law, tests=None):
    tests = tests or tmd_tests()
    rows = []
    for t in tests:
        mq, me, r = lab_errors(law, t)
        rows.append(dict(test=t["name"], e0=t["e0"], p0=t["p0"], mean_q=mq, mean_ev=me,
                         drop=max_drop(r["eps_a"], r["q"]), run=r, lab=t))
    return rows


def measure_csl(law, e0s=(0.95, 0.75), p0s=(50e3, 100e3, 200e3, 400e3), eps_max=0.60):
    rows = []
    for e0 in e0s:
        for p0 in p0s:
            r = drained(law, e0, p0, eps_max=eps_max)
            ok = (not r["failed"]) and r["eps_a"].size and r["eps_a"][-1] > eps_max - 1e-6
            rows.append(dict(e0=e0, p0=p0, ok=ok, e_end=r["e"][-1] if ok else math.nan,
                             p_end=r["p"][-1] if ok else math.nan,
                             drop=max_drop(r["eps_a"], r["q"]), run=r))
    good = [r for r in rows if r["ok"]]
    if len(good) >= 2:
        x = np.log([r["p_end"] for r in good])
        y = np.array([r["e_end"] for r in good])
        slope, a = np.polyfit(x, y, 1)
        lam = -slope
        resid = float(np.max(np.abs(y - (a + slope * x))))
    else:
        lam, a, resid = math.nan, math.nan, math.nan
    return dict(rows=rows, lam=lam, a=a, dec=lam * math.log(4.0), resid=resid)


def measure_drop(law, cases=((0.95, 200e3), (0.85, 100e3), (0.75, 400e3)), eps_max=0.40):
    rows = []
    for e0, p0 in cases:
        r = drained(law, e0, p0, eps_max=eps_max)
        rows.append(dict(e0=e0, p0=p0, failed=r["failed"], end=float(r["eps_a"][-1]) if
                         r["eps_a"].size else 0.0, drop=max_drop(r["eps_a"], r["q"]), run=r))
    return rows


def make_law(mech, kw):
    return Law.shipped(mech=mech, **kw).build()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--mech", default="off")
    ap.add_argument("--law", default="{}", help="JSON dict of Law fields")
    ap.add_argument("--what", default="oed,csl,drop,lab")
    ap.add_argument("--tag", default=None)
    args = ap.parse_args(argv)
    kw = json.loads(args.law)
    law = make_law(args.mech, kw)
    tag = args.tag or args.mech
    what = args.what.split(",")
    out = {"tag": tag, "mech": args.mech, "law": kw}
    t0 = time.time()
    if "oed" in what:
        rows = measure_oed(law)
        for r in rows:
            print(f"{r['test']:5s} de model/lab {r['de_ratio']:.3f}  recovered model "
                  f"{r['rec_model']:.3f} lab {r['rec_lab']:.3f}", flush=True)
        out["oed"] = [{k: v for k, v in r.items() if k != "curve"} for r in rows]
        np.savez(RESULTS / f"oed_{tag}.npz", **{r["test"]: r["curve"] for r in rows})
    if "drop" in what:
        rows = measure_drop(law)
        for r in rows:
            print(f"drained e0 {r['e0']} p0 {r['p0'] / 1e3:.0f}: max drop {r['drop']:.2f} % "
                  f"(to {100 * r['end']:.1f} %{', failed' if r['failed'] else ''})", flush=True)
        out["drop"] = [{k: v for k, v in r.items() if k != "run"} for r in rows]
        np.savez(RESULTS / f"drop_{tag}.npz", **{
            f"e{r['e0']}_p{int(r['p0'] / 1e3)}": np.column_stack(
                [r["run"]["eps_a"], r["run"]["q"], r["run"]["p"], r["run"]["e"]])
            for r in rows})
    if "csl" in what:
        c = measure_csl(law)
        print(f"CSL: lambda {c['lam']:.4f}, e_c(100) - e_c(400) {c['dec']:.4f}, max residual "
              f"{c['resid']:.4f}; max drop in these runs "
              f"{max(r['drop'] for r in c['rows']):.2f} %", flush=True)
        out["csl"] = dict(lam=c["lam"], a=c["a"], dec=c["dec"], resid=c["resid"],
                          rows=[{k: v for k, v in r.items() if k != "run"}
                                for r in c["rows"]])
        np.savez(RESULTS / f"csl_{tag}.npz", **{
            f"e{r['e0']}_p{int(r['p0'] / 1e3)}": np.column_stack(
                [r["run"]["eps_a"], r["run"]["q"], r["run"]["p"], r["run"]["e"]])
            for r in c["rows"]})
    if "lab" in what:
        rows = measure_lab(law)
        mq = float(np.mean([r["mean_q"] for r in rows]))
        me = float(np.mean([r["mean_ev"] for r in rows]))
        print(f"lab: mean q error {mq:.2f} % of peak, eps_v {me:.3f} %; max drop "
              f"{max(r['drop'] for r in rows):.2f} %", flush=True)
        out["lab"] = dict(mean_q=mq, mean_ev=me, rows=[
            {k: v for k, v in r.items() if k not in ("run", "lab")} for r in rows])
        np.savez(RESULTS / f"lab_{tag}.npz", **{
            r["test"]: np.column_stack([r["run"]["eps_a"], r["run"]["q"], r["run"]["eps_v"],
                                        r["run"]["e"]]) for r in rows})
    out["wall_s"] = time.time() - t0
    path = RESULTS / f"measure_{tag}.json"
    old = json.loads(path.read_text()) if path.exists() else {}
    old.update(out)
    path.write_text(json.dumps(old, indent=1, default=float))
    print(f"({out['wall_s']:.0f} s) -> {path}")


if __name__ == "__main__":
    main()
