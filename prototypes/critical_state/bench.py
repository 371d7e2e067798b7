"""Cost of one prototype step per meso-structure: renewal mechanisms against 'none'.

Drives one point (axisym:48x48+sym, 576 meso-structures) through a drained test to 20 %
to get a realistic state (buckled, sliding, renewed), then times ``kernel_cs.step`` on
that state, repeated, for the same increment. Prints ns per meso-structure and per call
and the ratio to 'none' (the prototype's own baseline, same build and same code path).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import kernel_cs as kc  # noqa: E402
from point import Law, Point, isotropic  # noqa: E402


def bench(mech, p1, p2, n=3000, oset="axisym:48x48+sym"):
    law = Law(mech=mech, p1=p1, p2=p2, orientations=oset, kn_over_r_g=1.81e8, phi_g=29.2,
              kt_over_kn=0.81).build()
    pt = Point(law, 0.85)
    isotropic(pt, 100e3)
    for _ in range(200):  # 20 % axial strain at constant volume-ish (b = -a/3): a rough state
        sa, sr, _ = pt.trial(1e-3, -0.4e-3)
        pt.accept(sa, sr)
        pt.commit_events()
    pt.trial(1e-4, -0.4e-4)
    t = time.perf_counter()
    for _ in range(n):
        pt.trial(1e-4, -0.4e-4)
    dt = (time.perf_counter() - t) / n
    alive = int(((pt.slots[:, kc.ST].astype(int) & kc.BUCKLED_A) == 0).sum())
    return dt, alive, pt.slots.shape[0]


if __name__ == "__main__":
    base = None
    for mech, p1, p2 in (("none", 0, 0), ("reform", 0.01, 1.0), ("fabric", 0.027, 1.0),
                         ("column", 1.0, 1.0), ("turnover", 0.027, 1.0), ("none", 0, 0)):
        dt, alive, nk = bench(mech, p1, p2)
        base = dt if base is None else base
        print(f"{mech:9s} {1e6 * dt:8.2f} us/call  {1e9 * dt / nk:6.1f} ns per slot  "
              f"{1e9 * dt / max(alive, 1):6.1f} ns per live slot ({alive}/{nk} live)  "
              f"ratio {dt / base:.2f}")
