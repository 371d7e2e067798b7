"""The drop criterion on the whole grid, and two undrained checks, for a few laws.

Drained, e0 0.70 to 1.00 in steps of 0.05, p0 50, 100, 200, 400 kPa, to 40 %: the largest
fall of q over any 1e-3 of axial strain (% of q), with ``axisym:16x16+sym`` and
``axisym:32x32+sym``. Undrained from 200 kPa: e0 1.00 should liquefy (p < 0.1 p0 within
15 %), e0 0.75 dilate (p > p0 at 5 %). -> ``results/grid.json``, ``results/grid.md``.

    PYTHONPATH=. NUMBA_CACHE_DIR=.numba-cache nice -n 15 python3 prototypes/volumetric/grid.py
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from measure import make_law  # noqa: E402
from point_vol import drained, max_drop, undrained  # noqa: E402
from table import MECH_OF, law_kw  # noqa: E402

TAGS = ("off", "gradual_s", "rearr_gradual", "ship")
E0S = (0.70, 0.75, 0.80, 0.85, 0.90, 0.95, 1.00)
P0S = (50e3, 100e3, 200e3, 400e3)


def main():
    out = {}
    lines = ["| law | set | max drop, % (<= 3) | runs over 3 % (of 28) | failed runs "
             "| undrained e0 1.00: eps_a at p < 0.1 p0 (<= 15 %) "
             "| undrained e0 0.75: p / p0 at 5 % (> 1) |",
             "|---|---|---|---|---|---|---|"]
    for tag in TAGS:
        mech, kw = MECH_OF.get(tag, tag), law_kw(tag)
        row = {}
        for oset in ("axisym:16x16+sym", "axisym:32x32+sym"):
            law = make_law(mech, dict(kw, orientations=oset))
            drops, failed = [], 0
            for e0 in E0S:
                for p0 in P0S:
                    r = drained(law, e0, p0, eps_max=0.40)
                    failed += int(r["failed"])
                    drops.append(max_drop(r["eps_a"], r["q"]))
            row[oset] = dict(max=float(max(drops)), over=int(sum(d > 3 for d in drops)),
                             failed=failed, drops=[float(d) for d in drops])
        law = make_law(mech, kw)
        u1 = undrained(law, 1.00, 200e3)
        liq = u1["p"] < 0.1 * 200e3
        liq_at = float(u1["eps_a"][np.argmax(liq)]) if liq.any() else float("nan")
        u2 = undrained(law, 0.75, 200e3, eps_max=0.06)
        p5 = float(np.interp(0.05, u2["eps_a"], u2["p"]) / 200e3)
        row["undrained"] = dict(liquefied_at=liq_at, p_over_p0_at_5=p5)
        out[tag] = row
        for oset in ("axisym:16x16+sym", "axisym:32x32+sym"):
            x = row[oset]
            lines.append(f"| {tag} | {oset} | {x['max']:.2f} | {x['over']} | {x['failed']} | "
                         f"{100 * liq_at:.1f} % | {p5:.2f} |")
        print(lines[-2], lines[-1], sep="\n", flush=True)
    (HERE / "results" / "grid.json").write_text(json.dumps(out, indent=1))
    (HERE / "results" / "grid.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
