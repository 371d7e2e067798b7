"""How the second-gradient modulus D sets the band: one mesh, several D (issue 13, item 3).

Runs ``demos/biaxial.py`` once per D (``--quick`` material and steps, ``--nx`` cells
across, to ``--final-strain``) and writes one row per run to ``--table``: D, the
band's angle and width (FWHM of the accumulated deviatoric strain across it, see
:mod:`h3d_fenicsx.fem.band`), the peak force, the force at the end, cells, wall time.
Each run is a subprocess (``mpirun -n RANKS`` with ``--ranks``)::

    python demos/biaxial_d_study.py --D 0 10 30 100 --nx 8

A row whose run collapsed (exit status 1) keeps what it measured at its last step.
"""

import argparse
import csv
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
COLUMNS = ["D_N", "nx", "cells", "h_mm", "band_found", "band_angle_deg", "band_width_mm",
           "peak_force_N",
           "eps_a_at_peak", "final_eps_a", "final_force_N", "status", "wall_s"]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--D", type=float, nargs="+", default=[0.0, 10.0, 30.0, 100.0])
    parser.add_argument("--nx", type=int, default=8)
    parser.add_argument("--final-strain", type=float, default=5.0, help="%%")
    parser.add_argument("--ranks", type=int, default=1)
    parser.add_argument("--output", type=Path, default=Path("results/biaxial_d_study"))
    parser.add_argument("--table", type=Path, default=HERE / "report" / "biaxial_D_table.csv")
    args = parser.parse_args(argv)
    if any(d < 0 for d in args.D):
        print(f"error: D = {min(args.D)!r} N is not allowed: it must be >= 0")
        return 2
    rows = []
    for D in args.D:
        out = args.output / f"D{D:g}"
        command = [sys.executable, str(HERE / "biaxial.py"), "--quick", "--nx", str(args.nx),
                   "--D", str(D), "--final-strain", str(args.final_strain), "--output", str(out)]
        if args.ranks > 1:
            command = ["mpirun", "-n", str(args.ranks), *command]
        t0 = time.perf_counter()
        result = subprocess.run(command, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        if result.returncode not in (0, 1):
            print(result.stdout[-2000:], result.stderr[-2000:])
            return result.returncode
        band = json.loads((out / "band.json").read_text())
        fd = np.genfromtxt(out / "force_displacement.csv", delimiter=",", names=True)
        k = int(np.argmax(fd["force_N_per_m"]))
        rows.append({"D_N": D, "nx": args.nx, "cells": band["cells"],
                     "h_mm": 50.0 / args.nx, "band_found": band.get("band_found", True),
                     "band_angle_deg": band["band_angle_deg"],
                     "band_width_mm": round(band["band_width_mm"], 2),
                     "peak_force_N": round(float(fd["force_N_per_m"][k]), 1),
                     "eps_a_at_peak": round(float(fd["eps_a"][k]), 5),
                     "final_eps_a": round(float(fd["eps_a"][-1]), 5),
                     "final_force_N": round(float(fd["force_N_per_m"][-1]), 1),
                     "status": "collapsed" if result.returncode == 1 else "done",
                     "wall_s": round(wall, 1)})
        print(rows[-1], flush=True)
    args.table.parent.mkdir(parents=True, exist_ok=True)
    with args.table.open("w", newline="") as f:
        w = csv.DictWriter(f, COLUMNS)
        w.writeheader()
        w.writerows(rows)
    print(f"table written to {args.table}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
