"""What the 3D-H law does under undrained cyclic loading (a property of the model).

Run it (any Python with NumPy, Numba and matplotlib; a few minutes)::

    python demos/cyclic_undrained.py                  # writes demos/report/cyclic_undrained.*
    python demos/cyclic_undrained.py --q-max 100e3 --name cyclic_undrained_100kPa
    python demos/cyclic_undrained.py --q-min=-30e3 --q-max 30e3 --name cyclic_undrained_two_way

From top to bottom:

1. the shipped law (default parameters and orientation set) is compressed
   isotropically to ``--p0`` at one material point;
2. it is cycled undrained (constant volume) between q = ``--q-max`` and ``--q-min``
   (one-way loading by default; a negative ``--q-min`` makes it two-way, compression
   and extension), each branch in axial strain increments ``--d-eps`` and landing
   exactly on its q limit, for ``--cycles`` cycles, or until the mean stress falls
   below 10 % of p0 (counted as liquefied) or a branch cannot reach its limit any more
   (the specimen can no longer carry it);
3. it writes ``NAME.csv`` (``--name``, default ``cyclic_undrained``; one row per
   step with the cycle number, eps_a, q, p, e and the buckled fraction) and ``NAME.png``
   (q against eps_a, the q-p path, p and the axial strain range against the cycle
   number), and prints, per cycle, the mean stress at its end and the strain range.

Signs as in the laboratory: compression positive, stresses in Pa (kPa in the plots).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from h3d_fenicsx.point import paths
from h3d_fenicsx.point.driver import DriverError
from h3d_fenicsx.point.laboratory import make_h3d_material

HERE = Path(__file__).resolve().parent


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--p0", type=float, default=100e3, help="confining pressure (Pa)")
    ap.add_argument("--q-max", type=float, default=80e3, help="upper deviator limit (Pa)")
    ap.add_argument("--q-min", type=float, default=0.0, help="lower deviator limit (Pa)")
    ap.add_argument("--cycles", type=int, default=20, help="number of cycles")
    ap.add_argument("--d-eps", type=float, default=5e-5, help="axial strain increment")
    ap.add_argument("--out", type=Path, default=HERE / "report", help="output folder")
    ap.add_argument("--name", default="cyclic_undrained", help="output file name stem")
    args = ap.parse_args(argv)
    for name in ("p0", "d_eps"):
        v = getattr(args, name)
        if not (np.isfinite(v) and v > 0):
            print(f"error: --{name.replace('_', '-')} = {v!r} must be finite and > 0")
            return 2
    if not (np.isfinite(args.q_max) and np.isfinite(args.q_min) and args.q_max > args.q_min):
        print(f"error: --q-max = {args.q_max!r} and --q-min = {args.q_min!r}: need finite "
              "values with q-max > q-min")
        return 2
    if args.cycles < 1:
        print(f"error: --cycles = {args.cycles} must be >= 1")
        return 2

    material = make_h3d_material()
    iso = paths.run_programme(material, [paths.Stage("isotropic", p=args.p0)])
    state, strain = iso.state, iso.end_strain
    pieces, ends, reason = [], [], ""
    for cycle in range(1, args.cycles + 1):
        stages = paths.cyclic_stages(1, drained=False, q_max=args.q_max, q_min=args.q_min,
                                     d_eps=args.d_eps)
        try:
            res = paths.run_programme(material, stages, state=state, strain=strain)
        except DriverError as exc:
            reason = f"cycle {cycle}: {exc}"
            break
        state, strain = res.state, res.end_strain
        pieces.append((cycle, res))
        p_end = res.p[-1]
        ea = res.eps_a  # from the start of this cycle
        ends.append((cycle, p_end, ea.max() - ea.min()))
        print(f"cycle {cycle:3d}: p at the end {p_end / 1e3:8.2f} kPa, axial strain range "
              f"{100 * (ea.max() - ea.min()):.4f} %", flush=True)
        if p_end < 0.1 * args.p0:
            reason = f"liquefied in cycle {cycle}: p = {p_end / 1e3:.2f} kPa < 10 % of p0"
            break
    if not pieces:
        print(f"error: no cycle completed ({reason})")
        return 1
    if reason:
        print(reason)

    # One record for the whole test; eps_a from the start of shearing.
    origin = iso.strain[-1, 0]  # the drivers record strains compression positive
    cols = {k: [] for k in ("cycle", "eps_a", "q_Pa", "p_Pa", "e", "buckled_fraction")}
    for cycle, res in pieces:
        cols["cycle"] += [cycle] * len(res.q)
        cols["eps_a"] += list(res.strain[:, 0] - origin)
        cols["q_Pa"] += list(res.q)
        cols["p_Pa"] += list(res.p)
        cols["e"] += list(res.e)
        cols["buckled_fraction"] += list(res.quantities["buckled_fraction"])
    args.out.mkdir(parents=True, exist_ok=True)
    data = np.column_stack([np.asarray(v, float) for v in cols.values()])
    np.savetxt(args.out / f"{args.name}.csv", data, delimiter=",", header=",".join(cols),
               comments="", fmt="%.10g")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 3, figsize=(15, 4.5))
    ea, q, p = 100 * data[:, 1], data[:, 2] / 1e3, data[:, 3] / 1e3
    ax[0].plot(ea, q, lw=0.8)
    ax[0].set(xlabel="axial strain (%)", ylabel="q (kPa)", title="stress-strain loops")
    ax[1].plot(p, q, lw=0.8)
    ax[1].set(xlabel="p (kPa)", ylabel="q (kPa)", title="effective stress path")
    c = np.array([x[0] for x in ends])
    ax[2].plot(c, [x[1] / 1e3 for x in ends], "o-", label="p at the end of the cycle (kPa)")
    ax2 = ax[2].twinx()
    ax2.plot(c, [100 * x[2] for x in ends], "s--", color="C1", label="axial strain range (%)")
    ax[2].set(xlabel="cycle", ylabel="p (kPa)", title="accumulation",
              ylim=(0.0, 1.05 * args.p0 / 1e3))
    ax2.set_ylabel("axial strain range (%)")
    ax2.set_ylim(0.0, 1.1 * max(100 * x[2] for x in ends))
    ax[2].legend(loc="lower left", fontsize=8)
    ax2.legend(loc="lower right", fontsize=8)
    for a in ax:
        a.grid(alpha=0.3)
    fig.suptitle(f"3D-H, undrained cycles q = {args.q_min / 1e3:g} to {args.q_max / 1e3:g} kPa, "
                 f"p0 = {args.p0 / 1e3:g} kPa" + (f"\n[{reason}]" if reason else ""),
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(args.out / f"{args.name}.png", dpi=110)
    print(f"wrote {args.out / (args.name + '.csv')} and {args.out / (args.name + '.png')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
