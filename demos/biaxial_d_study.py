"""How the second-gradient modulus D and the mesh set the band (issue 13, items 3 and 4).

Runs ``demos/biaxial.py`` once per (mesh, D) pair (``--quick`` material and steps,
``--nx`` cells across the 50 mm width, to ``--final-strain``) and writes one row per run
to ``--table``: the mesh size h, D, the band's width (FWHM of the accumulated deviatoric
strain across it, :mod:`h3d_fenicsx.fem.band`) and inclination, the peak force, the
force at twice the displacement of the peak, cells, wall time (and more). Each run is a
subprocess (``mpirun -n RANKS`` with ``--ranks``)::

    python demos/biaxial_d_study.py --D 0 10 30 100 --nx 8          # D on one mesh
    python demos/biaxial_d_study.py --mesh-study --ranks 2          # the mesh study

``--mesh-study``: the meshes h, h/2, h/4 (default ``--nx 10 20 40``: h = 5, 2.5, 1.25 mm,
the side of the squares) with the plain formulation (``D_N = 0``) and ``--D-chosen``, written to
``demos/report/biaxial_mesh_study.csv``. A row whose run collapsed (exit status 1) keeps
what it measured at its last step. Progress: one line per run, with an estimate of the
time left from the runs done (each finer mesh costs about 4x the previous one).
"""

import argparse
import csv
import itertools
import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
COLUMNS = ["h_mm", "D_N", "band_width_mm", "band_angle_deg", "peak_force_N",
           "force_at_2x_peak_disp_N", "cells", "wall_s", "nx", "band_found", "eps_a_at_peak",
           "final_eps_a", "final_force_N", "status"]
WIDTH_MM = 50.0


def force_at(fd, displacement_mm: float) -> float:
    """The platen force (N/m) at a top displacement, interpolated; NaN beyond the run."""
    u, f = fd["top_displacement_mm"], fd["force_N_per_m"]
    return float(np.interp(displacement_mm, u, f)) if displacement_mm <= u[-1] else math.nan


def run_one(args, nx: int, D: float) -> dict:
    out = args.output / f"nx{nx}_D{D:g}"
    command = [sys.executable, str(HERE / "biaxial.py"), "--quick", "--nx", str(nx),
               "--D", str(D), "--final-strain", str(args.final_strain), "--output", str(out),
               "--write-every", "0", "--diagonal", args.diagonal]
    if args.ranks > 1:
        command = ["mpirun", "-n", str(args.ranks), *command]
    t0 = time.perf_counter()
    result = subprocess.run(command, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    (args.output / f"nx{nx}_D{D:g}.log").write_text(result.stdout + result.stderr)
    if result.returncode not in (0, 1):
        raise RuntimeError(f"run nx = {nx}, D = {D:g} failed (status {result.returncode}): "
                           f"{result.stdout[-500:]} {result.stderr[-500:]}")
    band = json.loads((out / "band.json").read_text())
    fd = np.genfromtxt(out / "force_displacement.csv", delimiter=",", names=True)
    k = int(np.argmax(fd["force_N_per_m"]))
    return {"h_mm": WIDTH_MM / nx, "D_N": D, "band_width_mm": round(band["band_width_mm"], 2),
            "band_angle_deg": band["band_angle_deg"],
            "peak_force_N": round(float(fd["force_N_per_m"][k]), 1),
            "force_at_2x_peak_disp_N": round(force_at(fd, 2 * fd["top_displacement_mm"][k]), 1),
            "cells": band["cells"], "wall_s": round(wall, 1), "nx": nx,
            "band_found": band.get("band_found", True),
            "eps_a_at_peak": round(float(fd["eps_a"][k]), 5),
            "final_eps_a": round(float(fd["eps_a"][-1]), 5),
            "final_force_N": round(float(fd["force_N_per_m"][-1]), 1),
            "status": "collapsed" if result.returncode == 1 else "done"}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--D", type=float, nargs="+", default=None,
                        help="second-gradient moduli (N) [default: 0 10 30 100]")
    parser.add_argument("--nx", type=int, nargs="+", default=None,
                        help="cells across the width, one mesh each [default: 8]")
    parser.add_argument("--mesh-study", action="store_true",
                        help="meshes 10 20 40 with D = 0 and --D-chosen")
    parser.add_argument("--D-chosen", type=float, default=8.0,
                        help="the regularised D of the mesh study (N)")
    parser.add_argument("--final-strain", type=float, default=5.0, help="%%")
    parser.add_argument("--diagonal", choices=["right", "left", "crossed"], default="crossed",
                        help="how each square is cut into triangles (crossed: 4, else 2)")
    parser.add_argument("--ranks", type=int, default=1)
    parser.add_argument("--output", type=Path, default=Path("results/biaxial_study"))
    parser.add_argument("--table", type=Path, default=None,
                        help="CSV [default: demos/report/biaxial_D_table.csv, or "
                             "biaxial_mesh_study.csv with --mesh-study]")
    args = parser.parse_args(argv)
    if args.mesh_study:
        args.nx = args.nx or [10, 20, 40]
        args.D = args.D or [0.0, args.D_chosen]
        args.table = args.table or HERE / "report" / "biaxial_mesh_study.csv"
    args.nx = args.nx or [8]
    args.D = args.D or [0.0, 10.0, 30.0, 100.0]
    args.table = args.table or HERE / "report" / "biaxial_D_table.csv"
    if min(args.D) < 0 or not all(map(math.isfinite, args.D)):
        print(f"error: D = {min(args.D)!r} N is not allowed: it must be finite and >= 0")
        return 2
    if min(args.nx) < 1:
        print(f"error: nx = {min(args.nx)!r} is not allowed: it must be >= 1")
        return 2
    args.output.mkdir(parents=True, exist_ok=True)
    runs = sorted(itertools.product(args.nx, args.D))
    cost = {nx: (nx / min(args.nx)) ** 2 for nx in args.nx}  # ~ cells
    total = sum(cost[nx] for nx, _ in runs)
    rows, done, t_start = [], 0.0, time.perf_counter()
    for nx, D in runs:
        try:
            rows.append(run_one(args, nx, D))
        except RuntimeError as exc:
            print(f"error: {exc}")
            return 1
        done += cost[nx]
        elapsed = time.perf_counter() - t_start
        print(f"{rows[-1]}  [{len(rows)}/{len(runs)}, about "
              f"{elapsed * (total - done) / done / 60:.0f} min left]", flush=True)
        args.table.parent.mkdir(parents=True, exist_ok=True)
        with args.table.open("w", newline="") as f:  # rewritten after every run
            w = csv.DictWriter(f, COLUMNS)
            w.writeheader()
            w.writerows(rows)
    print(f"table written to {args.table}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
