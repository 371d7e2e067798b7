"""Does M4 `turnover` reach one critical state if sheared further? Drained, to 100 % (log).

Fitted parameters (README, lab fit), axisym:16x16+sym, p0 = 100 and 400 kPa, e0 = 0.70 and
1.00. Writes results/long_shear.csv (e and the running median of q/p over 21 increments
at eps_a = 20, 40, 60, 80, 100 %) and results/long_shear.png.

    PYTHONPATH=. NUMBA_CACHE_DIR=/tmp/numba-cs nice -n 10 python3 \
        prototypes/critical_state/long_shear.py
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from point import Law, drained  # noqa: E402

OUT = Path(__file__).resolve().parent / "results"
AT = (0.2, 0.4, 0.6, 0.8, 1.0)


def main():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    law = Law(mech="turnover", p1=0.0367, p2=1.0, kn_over_r_g=1.858e8, kt_over_kn=0.893,
              phi_g=29.11).build()
    rows = []
    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    for p0, col in ((100e3, "tab:orange"), (400e3, "tab:red")):
        for e0, ls in ((0.70, "-"), (1.00, ":")):
            r = drained(law, e0, p0, eps_max=1.0)
            eta = r["q"] / r["p"]
            med = np.array([np.median(eta[max(0, i - 20):i + 1]) for i in range(len(eta))])
            for x in AT:
                i = np.searchsorted(r["eps_a"], x - 1e-9)
                i = min(i, len(eta) - 1)
                rows.append(dict(p0_kPa=p0 / 1e3, e0=e0, eps_a=x, e=f"{r['e'][i]:.4f}",
                                 eta_median21=f"{med[i]:.3f}"))
            lab = f"{p0 / 1e3:.0f} kPa, e0 {e0:.2f}"
            ax[0].plot(100 * r["eps_a"], med, ls, color=col, lw=1, label=lab)
            ax[1].plot(100 * r["eps_a"], r["e"], ls, color=col, lw=1)
            print(rows[-5:], flush=True)
    ax[0].set_ylabel("q/p (running median of 21 increments)")
    ax[1].set_ylabel("e")
    for a in ax:
        a.set_xlabel("axial strain (log, %)")
        a.axvspan(30, 40, color="0.9")
    ax[0].legend(fontsize=7)
    fig.suptitle("M4 turnover, fitted KFS parameters, drained to 100 % (log strain)")
    fig.tight_layout()
    fig.savefig(OUT / "long_shear.png", dpi=110)
    with open(OUT / "long_shear.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


if __name__ == "__main__":
    main()
