"""Cost per meso-structure of the prototype step (+ renewal) against the mechanism off.

A state sheared to 5 % (drained, e0 0.85, 100 kPa) is stepped repeatedly by the same
increment (trial steps, nothing committed: what a Newton iteration costs) and renewed
once per step; the time per call over the number of meso-structures, best of 5 repeats.
The same prototype code for every mechanism, so the ratios are what the mechanism adds.

    PYTHONPATH=. NUMBA_CACHE_DIR=.numba-cache nice -n 15 python3 prototypes/volumetric/bench.py
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import kernel_vol as kv  # noqa: E402
from point_vol import Law, Point, _solve_lateral, isotropic  # noqa: E402

MECHS = {
    "off": {},
    "hertz": dict(hz_ref=1e-3, hz_exp=0.5),
    "rearr": dict(gam_v=3.5, den_m=0.667),
    "pren": dict(cs_lam=0.02),
    "gradual": dict(rho=0.3),
    "rearr+gradual": dict(gam_v=3.5, den_m=0.667, rho=0.3),
    "rearr+pren+gradual": dict(gam_v=3.5, den_m=0.667, cs_lam=0.02, rho=0.3),
}


def sheared(law):
    pt = Point(law, 0.85)
    isotropic(pt, 100e3)
    b = 0.0
    for _ in range(50):
        b, res = _solve_lateral(pt, 1e-3, 100e3, b, 1e-4)
        pt.accept(res[1], res[2])
        kv.commit(pt.slots)
        pt.renew()
    return pt, b


def time_it(pt, b, n=400):
    L = pt.law
    best = np.inf
    slots, ptv = pt.slots.copy(), pt.pt.copy()
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(n):
            kv.step(slots, ptv, 1e-3, b, L.n1sq, L.t1sq, L.w1sq, L.kn, L.kt, L.mu, L.two_r,
                    pt.v0, L.mp, pt.s1, pt.p1)
        t1 = time.perf_counter()
        s2, p2 = slots.copy(), ptv.copy()
        for _ in range(n):
            s2[:] = slots
            p2[:] = ptv
            p2[kv.EA] += 1e-3
            kv.renew(s2, p2, pt.e0, L.gamma_t, L.chi, L.two_r, L.n1sq, L.weights, L.mp)
        t2 = time.perf_counter()
        best = min(best, (t1 - t0 + t2 - t1) / n)
    return best / slots.shape[0]


def main():
    rows = {}
    for name, kw in MECHS.items():
        law = Law.shipped(mech=name, orientations="axisym:32x32+sym", **kw).build()
        pt, b = sheared(law)
        time_it(pt, b, 5)  # compile
        rows[name] = time_it(pt, b)
    out = {k: dict(ns_per_meso=1e9 * v, ratio=v / rows["off"]) for k, v in rows.items()}
    for k, v in out.items():
        print(f"{k:22s} {v['ns_per_meso']:7.1f} ns per meso-structure and step  "
              f"x{v['ratio']:.2f}")
    (HERE / "results" / "bench.json").write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
