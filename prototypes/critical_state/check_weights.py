"""Check: in M2 `fabric` and M4 `turnover` the weights stay positive and sum_k w_k + P = 1.

Drained shear to 30 % at 100 kPa from e0 = 0.85 with the fitted parameters; prints the
largest deviation of the sum from one and the smallest living weight.

    PYTHONPATH=. NUMBA_CACHE_DIR=/tmp/numba-cs nice -n 10 python3 \
        prototypes/critical_state/check_weights.py
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import kernel_cs as kc  # noqa: E402
from point import Law, Point, _solve_lateral, isotropic  # noqa: E402


def main():
    for mech in ("fabric", "turnover"):
        law = Law(mech=mech, p1=0.0367, p2=1.0, kn_over_r_g=1.858e8, kt_over_kn=0.893,
                  phi_g=29.11).build()
        pt = Point(law, 0.85)
        isotropic(pt, 100e3)
        b = 0.0
        worst = 0.0
        wmin = 1.0
        for _ in range(300):
            b, res = _solve_lateral(pt, 1e-3, 100e3, b, 1e-4)
            pt.accept(res[1], res[2])
            for _ in range(30):
                nb, nr = pt.commit_events()
                if nb + nr == 0:
                    break
                _, res = _solve_lateral(pt, 0.0, 100e3, 0.0, 1e-4)
                pt.accept(res[1], res[2])
            alive = (pt.slots[:, kc.ST].astype(int) & kc.BUCKLED_A) == 0
            tot = pt.slots[alive, kc.W].sum() + pt.pt[kc.POOL]
            worst = max(worst, abs(tot - 1.0))
            wmin = min(wmin, pt.slots[alive, kc.W].min())
        print(f"{mech}: max |sum w + P - 1| = {worst:.1e}, smallest living weight {wmin:.1e}, "
              f"pool at 30 % {pt.pt[kc.POOL]:.3f}")


if __name__ == "__main__":
    main()
