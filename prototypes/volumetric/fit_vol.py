"""Rough fit of one prototype mechanism on the ten KFS drained and four oedometer tests.

One parameter set; the drained tests from their e0 after consolidation and p0, the
oedometer tests from the laboratory e at 25 kPa (:mod:`measure`). Objective: the sum of
squares of the criteria's normalised misses,

    J = 2 (q_err / 7 %)^2 + 2 (eps_v_err / 0.6 %)^2
        + 0.5 sum_OE (ln(de_model / de_lab) / ln 1.2)^2
        + 0.5 sum_OE ((rec_model - rec_lab) / 0.1)^2

(with ``--csl`` also 2 ((0.03 - (e_c(100) - e_c(400)))_+ / 0.005)^2; q_err, eps_v_err:
the means over the ten tests at eps_a = 1, 2, 5, 10, 15, 20 %), so that each term is
below its weight where its criterion is met. Nelder-Mead on the named parameters (log
scale for the positive scale parameters, clipped to bounds).

    PYTHONPATH=. NUMBA_CACHE_DIR=.numba-cache nice -n 15 \
        python3 prototypes/volumetric/fit_vol.py --mech rearr \
        --fit kn_over_r_g,phi_g,gamma_t,gam_v,den_m --start '{"gam_v": 3, "den_m": 4}' --maxfev 90
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
from scipy.optimize import minimize

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from measure import (  # noqa: E402
    RESULTS,
    make_law,
    measure_csl,
    measure_lab,
    measure_oed,
    oed_tests,
    tmd_tests,
)
from point_vol import Law  # noqa: E402

BOUNDS = {"kn_over_r_g": (1e7, 2e9), "kt_over_kn": (0.05, 1.5), "phi_g": (10.0, 50.0),
          "gamma_t": (3e-3, 0.3), "hz_ref": (1e-5, 0.1), "hz_exp": (0.0, 1.0),
          "gam_v": (5e-4, 100.0), "chi_v": (0.0, 1.0), "den_m": (0.0, 8.0),
          "cs_lam": (0.0, 0.2), "cs_ref": (1e-6, 0.1), "rho": (0.005, 1.0)}
LOG = {"kn_over_r_g", "gamma_t", "hz_ref", "gam_v", "rho", "cs_ref"}


def evaluate(law, oed, tmd, csl=False):
    o = measure_oed(law, oed)
    lab = measure_lab(law, tmd)
    mq = float(np.mean([r["mean_q"] for r in lab]))
    me = float(np.mean([r["mean_ev"] for r in lab]))
    ratio = np.array([r["de_ratio"] for r in o])
    drec = np.array([r["rec_model"] - r["rec_lab"] for r in o])
    bad = ~np.isfinite(ratio) | (ratio <= 0)
    lr = np.where(bad, 3.0, np.log(np.where(bad, 1.0, ratio)) / math.log(1.2))
    dr = np.where(np.isfinite(drec), drec / 0.1, 10.0)
    j = 2 * (mq / 7) ** 2 + 2 * (me / 0.6) ** 2 + 0.5 * np.sum(lr ** 2) + 0.5 * np.sum(dr ** 2)
    info = dict(mean_q=mq, mean_ev=me, ratio=ratio.tolist(), rec=[r["rec_model"] for r in o])
    if csl:
        c = measure_csl(law)
        dec = c["dec"] if math.isfinite(c["dec"]) else 0.0
        j += 2 * (max(0.0, 0.03 - dec) / 0.005) ** 2
        info["csl_dec"] = dec
    return float(j), info


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--mech", required=True)
    ap.add_argument("--fit", required=True)
    ap.add_argument("--start", default="{}")
    ap.add_argument("--maxfev", type=int, default=60)
    ap.add_argument("--tag", default=None)
    ap.add_argument("--csl", action="store_true",
                    help="add 2 ((0.03 - (e_c(100) - e_c(400)))_+ / 0.005)^2 to J")
    args = ap.parse_args(argv)
    names = args.fit.split(",")
    base = json.loads(args.start)
    ref = Law.shipped()
    x0 = []
    for n in names:
        v = base.get(n, getattr(ref, n))
        x0.append(math.log(v) if n in LOG else v)
    oed, tmd = oed_tests(), tmd_tests()
    hist = []
    t0 = time.time()

    def kw_of(x):
        kw = dict(base)
        for n, v in zip(names, x, strict=True):
            lo, hi = BOUNDS[n]
            kw[n] = min(max(math.exp(v) if n in LOG else v, lo), hi)
        return kw

    def f(x):
        kw = kw_of(x)
        try:
            j, info = evaluate(make_law(args.mech, kw), oed, tmd, args.csl)
        except Exception as exc:  # a collapsed run: a bad point of the simplex
            j, info = 1e3, dict(error=str(exc))
        hist.append(dict(j=j, kw=kw, **info))
        print(f"{len(hist):3d} J {j:8.3f} " + " ".join(f"{n}={kw[n]:.4g}" for n in names)
              + (f"  q {info['mean_q']:.1f} ev {info['mean_ev']:.2f} ratio "
                 f"{np.round(info['ratio'], 2)} rec {np.round(info['rec'], 2)}"
                 + (f" csl {info['csl_dec']:.4f}" if "csl_dec" in info else "")
                 if "mean_q" in info else "") + f" ({time.time() - t0:.0f} s)", flush=True)
        return j

    simplex = [np.array(x0, dtype=float)]
    for i, n in enumerate(names):
        x = np.array(x0, dtype=float)
        x[i] += 0.3 if n in LOG else (0.1 * (BOUNDS[n][1] - BOUNDS[n][0]))
        simplex.append(x)
    res = minimize(f, np.array(x0), method="Nelder-Mead",
                   options=dict(maxfev=args.maxfev, initial_simplex=np.array(simplex),
                                xatol=1e-3, fatol=1e-3))
    best = min(hist, key=lambda h: h["j"])
    tag = args.tag or args.mech
    out = dict(mech=args.mech, fit=names, best=best, n_eval=len(hist),
               wall_s=time.time() - t0, nm_x=kw_of(res.x))
    (RESULTS / f"fit_{tag}.log").write_text("\n".join(json.dumps(h, default=float)
                                                   for h in hist) + "\n")
    (RESULTS / f"fit_{tag}.json").write_text(json.dumps(out, indent=1, default=float))
    print(json.dumps(best, default=float))


if __name__ == "__main__":
    main()
