"""How the second-gradient modulus D and the mesh set the band.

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

At the end, for each D, how the two finest meshes agree (force up to twice the
displacement of the peak, band width) is printed and written beside the table
(``*_agreement.json``; ``--compare-only`` recomputes it from the run folders). Each run
writes a checkpoint every ``--checkpoint-minutes``; after an interruption ``--resume``
keeps the finished runs and continues the others from their checkpoints (bit for bit:
``demos/biaxial.py --restart``). ``max_rss_MiB``: the largest resident set of one
process (one rank) of the study so far.
"""

import argparse
import csv
import itertools
import json
import math
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
COLUMNS = ["h_mm", "D_N", "band_width_mm", "band_angle_deg", "peak_force_N",
           "force_at_2x_peak_disp_N", "cells", "wall_s", "nx", "band_found", "eps_a_at_peak",
           "final_eps_a", "final_force_N", "status", "max_rss_MiB"]
WIDTH_MM = 50.0


def force_at(fd, displacement_mm: float) -> float:
    """The platen force (N/m) at a top displacement, interpolated; NaN beyond the run."""
    u, f = fd["top_displacement_mm"], fd["force_N_per_m"]
    return float(np.interp(displacement_mm, u, f)) if displacement_mm <= u[-1] else math.nan


class StudyError(RuntimeError):
    """A run of the study failed, was interrupted, or cannot be resumed (one line)."""


def run_one(args, nx: int, D: float) -> dict:
    """One run of demos/biaxial.py (kept, or continued from its checkpoint, with
    ``--resume`` if it was made with the same options)."""
    out = args.output / f"nx{nx}_D{D:g}"
    log = args.output / f"nx{nx}_D{D:g}.log"
    options = args.output / f"nx{nx}_D{D:g}.json"
    command = [sys.executable, str(HERE / "biaxial.py"), "--quick", "--nx", str(nx),
               "--D", str(D), "--final-strain", str(args.final_strain), "--output", str(out),
               "--write-every", "0", "--diagonal", args.diagonal,
               "--checkpoint-minutes", str(args.checkpoint_minutes)]
    mine = {"diagonal": args.diagonal, "final_strain": args.final_strain,
            "ranks": args.ranks}
    if args.resume and options.is_file() and json.loads(options.read_text()) != mine:
        raise StudyError(f"cannot resume nx = {nx}, D = {D:g} N: {out} was run with "
                         f"{options.read_text().strip()}, this study has {json.dumps(mine)}")
    done = log.is_file() and (out / "band.json").is_file() and "results in" in log.read_text()
    if args.resume and done:  # finished before: its results as they are
        print(f"nx = {nx}, D = {D:g} N: done before, in {out}", flush=True)
        previous = log.read_text()
        status = 1 if "the run collapsed" in previous else 0
        rss = (float(previous.rsplit("max_rss_MiB=", 1)[-1].split()[0])
               if "max_rss_MiB=" in previous else math.nan)
    else:
        if args.resume and (out / "checkpoint" / "checkpoint.json").is_file():
            command += ["--restart", str(out)]
            print(f"nx = {nx}, D = {D:g} N: continuing from {out / 'checkpoint'}", flush=True)
        if args.ranks > 1:
            command = ["mpirun", "-n", str(args.ranks), *command]
        options.write_text(json.dumps(mine) + "\n")
        t0 = time.perf_counter()
        result = subprocess.run(command, capture_output=True, text=True)
        part = time.perf_counter() - t0
        # RUSAGE_CHILDREN: the largest resident set of any process waited for so far
        rss = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
        with log.open("a" if "--restart" in command else "w") as f:  # after the first part
            f.write(result.stdout + result.stderr + f"\nmax_rss_MiB={rss:.0f} wall_s={part:.1f}\n")
        if result.returncode == 3:
            raise StudyError(f"run nx = {nx}, D = {D:g} N was interrupted (checkpoint in "
                             f"{out / 'checkpoint'}): run the study again with --resume")
        if result.returncode not in (0, 1):
            raise StudyError(f"run nx = {nx}, D = {D:g} N failed (status {result.returncode}):"
                             f" {result.stdout[-500:]} {result.stderr[-500:]}")
        status = result.returncode
    # wall time: every part of a continued run (each part's line in the log)
    wall = sum(float(x.split()[0]) for x in log.read_text().split("wall_s=")[1:])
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
            "status": "collapsed" if status == 1 else "done", "max_rss_MiB": round(rss)}


def finest_agreement(output: Path, nx_coarse: int, nx_fine: int, D: float) -> dict:
    """How the two finest meshes of one D agree (the mesh study's criteria).

    The force of the coarser run is interpolated at the displacements of the finer one,
    up to twice the finer run's displacement at its peak; the difference is relative to
    the finer run's force at each displacement. Widths are compared from ``band.json``.
    """
    runs = {}
    for nx in (nx_coarse, nx_fine):
        folder = output / f"nx{nx}_D{D:g}"
        fd = np.genfromtxt(folder / "force_displacement.csv", delimiter=",", names=True)
        runs[nx] = (fd, json.loads((folder / "band.json").read_text()))
    (coarse, band_c), (fine, band_f) = runs[nx_coarse], runs[nx_fine]
    u, f = fine["top_displacement_mm"], fine["force_N_per_m"]
    u_end = min(2 * u[int(np.argmax(f))], u[-1], coarse["top_displacement_mm"][-1])
    at = np.append(u[(u > 0) & (u < u_end)], u_end)  # the fine run's steps, and u_end
    f_fine = np.interp(at, u, f)
    rel = np.abs(np.interp(at, coarse["top_displacement_mm"], coarse["force_N_per_m"])
                 - f_fine) / np.abs(f_fine)
    at_end = float(rel[-1])
    return {"D_N": D, "h_mm": [WIDTH_MM / nx_coarse, WIDTH_MM / nx_fine],
            "max_force_difference": float(rel.max()),
            "force_difference_at_2x_peak_disp": at_end,
            "compared_up_to_mm": float(u_end),
            "band_widths_mm": [band_c["band_width_mm"], band_f["band_width_mm"]],
            "width_difference": abs(band_c["band_width_mm"] / band_f["band_width_mm"] - 1),
            "bands_found": [band_c.get("band_found", True), band_f.get("band_found", True)]}


def fidelity(orientations: str = "turned:8x8x8+sym", p0: float = 200e3,
             final: float = 0.05) -> dict:
    """The study's orientation set against the default one at the material point: the
    drained plane-strain biaxial test at ``p0`` to ``final`` (0.1 % increments).

    Returns the relative difference of the peaks, the median and largest difference of q
    over the test (relative to the default set's peak), and the largest difference of
    eps_v (absolute).
    """
    from h3d_fenicsx import point as drivers
    from h3d_fenicsx.law.h3d import H3DMaterial
    from h3d_fenicsx.law.parameters import default_parameters
    from h3d_fenicsx.point.plane_strain import plane_strain_biaxial

    curves = {}
    for name in (orientations, "default"):
        law = H3DMaterial(default_parameters().with_overrides(orientations=name, substeps=1))
        iso = drivers.isotropic_compression(law, p0, 20, axis="x2")
        r = plane_strain_biaxial(law, iso.state, final, 1e-3, p0, strain=iso.end_strain)
        curves[name] = (r.meta["q_biaxial"], r.eps_v)
    (q, v), (q_ref, v_ref) = curves[orientations], curves["default"]
    peak = q_ref.max()
    return {"orientations": orientations, "peak_difference": q.max() / peak - 1,
            "eps_a_peak": [1e-3 * int(np.argmax(q)), 1e-3 * int(np.argmax(q_ref))],
            "median_q_difference": float(np.median(np.abs(q - q_ref)) / peak),
            "max_q_difference": float(np.abs(q - q_ref).max() / peak),
            "max_eps_v_difference": float(np.abs(v - v_ref).max())}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--D", type=float, nargs="+", default=None,
                        help="second-gradient moduli (N) [default: 0 10 30 100]")
    parser.add_argument("--nx", type=int, nargs="+", default=None,
                        help="cells across the width, one mesh each [default: 8]")
    parser.add_argument("--mesh-study", action="store_true",
                        help="meshes 10 20 40 with D = 0 and --D-chosen")
    parser.add_argument("--D-chosen", type=float, default=3.5,
                        help="the regularised D of the mesh study (N; demos/biaxial.py's "
                             "default)")
    parser.add_argument("--fidelity", action="store_true",
                        help="no runs: the --quick orientation set against the default one "
                             "at the material point (plane-strain biaxial, 200 kPa, to 5 %%)")
    parser.add_argument("--compare-only", action="store_true",
                        help="no runs: compare the two finest meshes of each D from the "
                             "folders of an earlier study in --output")
    parser.add_argument("--final-strain", type=float, default=5.0, help="%%")
    parser.add_argument("--diagonal", choices=["right", "left", "crossed"], default="right",
                        help="how each square is cut into triangles (crossed: 4, else 2)")
    parser.add_argument("--ranks", type=int, default=1)
    parser.add_argument("--resume", action="store_true",
                        help="keep the runs finished before in --output and continue the "
                             "unfinished ones from their checkpoints (demos/biaxial.py "
                             "--restart)")
    parser.add_argument("--checkpoint-minutes", type=float, default=5.0,
                        help="wall time between the checkpoints of each run")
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
    if args.compare_only:
        return report_agreement(args)
    if args.fidelity:
        print(json.dumps(fidelity()))
        return 0
    args.output.mkdir(parents=True, exist_ok=True)
    runs = sorted(itertools.product(args.nx, args.D))
    cost = {nx: (nx / min(args.nx)) ** 2 for nx in args.nx}  # ~ cells
    total = sum(cost[nx] for nx, _ in runs)
    rows, done, t_start = [], 0.0, time.perf_counter()
    for nx, D in runs:
        try:
            rows.append(run_one(args, nx, D))
        except StudyError as exc:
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
    return report_agreement(args)


def report_agreement(args) -> int:
    """Print how the two finest meshes agree for each D and write it beside the table."""
    if len(args.nx) < 2:
        return 0
    nx_coarse, nx_fine = sorted(args.nx)[-2:]
    results = []
    for D in args.D:
        try:
            a = finest_agreement(args.output, nx_coarse, nx_fine, D)
        except OSError as exc:
            print(f"error: cannot compare the meshes of D = {D:g} N: {exc}")
            return 2
        results.append(a)
        print(f"D = {D:g} N, h = {a['h_mm'][0]:g} and {a['h_mm'][1]:g} mm: force within "
              f"{100 * a['max_force_difference']:.2f} % up to {a['compared_up_to_mm']:.2f} mm "
              f"({100 * a['force_difference_at_2x_peak_disp']:.2f} % at twice the peak "
              f"displacement), widths {a['band_widths_mm'][0]:.2f} and "
              f"{a['band_widths_mm'][1]:.2f} mm ({100 * a['width_difference']:.1f} %)")
    path = args.table.with_name(args.table.stem + "_agreement.json")
    path.write_text(json.dumps(results, indent=2) + "\n")
    print(f"agreement written to {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
