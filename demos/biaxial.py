"""Plane-strain biaxial compression of a 3D-H specimen with a weaker zone (a skeleton).

Run it (inside the image, from the project folder)::

    python demos/biaxial.py --quick                 # a coarse run past the peak (< 1 min)
    mpirun -n 2 python demos/biaxial.py             # the default run
    python demos/biaxial.py --help                  # every option

The specimen (issue 13, item 4): 50 mm x 100 mm in plane strain, the confining
pressure as a traction on both sides, smooth rigid platens, the top platen displaced
down (:mod:`h3d_fenicsx.fem.biaxial`). With ``--D 0`` the plain displacement
formulation (P2); with ``--D > 0`` the local second-gradient mixed formulation
(:mod:`h3d_fenicsx.fem.second_gradient`: u P2, v P1, λ DG0; zero double forces on
the boundary).

The imperfection. The issue asks for a small *looser* zone; that needs a per-point
initial void ratio, which the kernel does not take yet. Until it does, the zone is
*weaker* instead: its points start from a pre-sheared state
(:func:`h3d_fenicsx.point.plane_strain.presheared_state`: drained compression of
``--weak-prestrain`` along x3, then back to the isotropic p0), in which some
meso-structures have buckled for good; it carries the same stress, so the initial
state is in equilibrium, with nearly the same void ratio. The zone is the disc
``--weak-zone X,Y,R`` (mm), in whole cells.

Writes in ``--output``: ``force_displacement.csv`` (top displacement in mm, platen
force in N per m of thickness, axial strain, q), ``history.csv`` (every column of
:func:`h3d_fenicsx.fem.biaxial.run_biaxial`), ``fields.xdmf/.h5`` (displacement,
stress and the law's per-point quantities as cell averages). Exit status 0: done;
1: the run collapsed (outputs kept); 2: a bad input (one line naming it, before any
work).

Not yet (issue 13, item 4): pictures, the band's width and angle and their comparison
with the Coulomb, Roscoe and Arthur angles, the mesh study, a measured choice of D.
"""

import argparse
import json
import math
import sys
import time
from pathlib import Path

from mpi4py import MPI

from h3d_fenicsx.law import parameters as h3d_parameters
from h3d_fenicsx.point.drivers import DriverError, check_writable_folder, parameters_from_cli

#: The default run and the --quick one (cells across the width, orientation set, axial
#: strain increment and final strain in %). --quick: turned:8x8x8+sym (775
#: meso-structures) is coarse (its buckling comes in bursts), but runs in seconds.
DEFAULTS = dict(nx=10, orientations="turned:12x12x12+sym", step=0.1, final_strain=10.0)
QUICK = dict(nx=4, orientations="turned:8x8x8+sym", step=0.1, final_strain=6.0)
#: The second-gradient modulus (N) until a mesh study chooses one (issue 13, item 4):
#: of order E l^2 for a softening modulus E ~ 1e7 Pa and a length l ~ 3 mm.
DEFAULT_D = 100.0


def parse_arguments(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        description="Plane-strain biaxial compression by finite elements (3D-H law).",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--quick", action="store_true",
                        help=f"a quick, coarse run: {QUICK} unless given explicitly")
    parser.add_argument("--nx", type=int, default=None,
                        help=f"cells across the width (2 nx along) [default: {DEFAULTS['nx']}]")
    parser.add_argument("--diagonal", choices=["right", "left", "crossed"], default="crossed",
                        help="how each square of the grid is cut into triangles")
    parser.add_argument("--mesh", type=Path, default=None,
                        help="a 2D gmsh mesh of the rectangle [0, W] x [0, H] instead of the "
                             "structured one (W, H from the mesh)")
    parser.add_argument("--width", type=float, default=50.0, help="specimen width (mm)")
    parser.add_argument("--height", type=float, default=100.0, help="specimen height (mm)")
    parser.add_argument("--D", type=float, default=DEFAULT_D,
                        help="second-gradient modulus (N); 0: the plain displacement "
                             "formulation")
    parser.add_argument("--penalty", type=float, default=0.0,
                        help="penalty r (Pa) on grad u - v (second gradient only)")
    parser.add_argument("--p0", type=float, default=200.0, help="confining pressure (kPa)")
    parser.add_argument("--final-strain", type=float, default=None,
                        help=f"final axial strain (%%) [default: {DEFAULTS['final_strain']}]")
    parser.add_argument("--step", type=float, default=None,
                        help=f"axial strain increment (%%) [default: {DEFAULTS['step']}]")
    parser.add_argument("--max-step", type=float, default=None,
                        help="largest axial strain increment (%%) [default: 2 x --step]")
    parser.add_argument("--min-step", type=float, default=1e-3,
                        help="smallest axial strain increment before giving up (%%)")
    parser.add_argument("--weak-zone", default="0,50,8", metavar="X,Y,R",
                        help="centre and radius (mm) of the weaker zone; 'none': no zone")
    parser.add_argument("--weak-prestrain", type=float, default=0.1,
                        help="pre-shear of the weaker zone (%%)")
    parser.add_argument("--write-every", type=int, default=10, help="fields every N steps")
    parser.add_argument("--output", type=Path, default=Path("results/biaxial"),
                        help="results folder")
    h3d_parameters.add_arguments(parser)
    args = parser.parse_args(argv)
    preset = QUICK if args.quick else DEFAULTS
    for key in ("nx", "step", "final_strain"):
        if getattr(args, key) is None:
            setattr(args, key, preset[key])
    if args.h3d_orientations is None:
        args.h3d_orientations = preset["orientations"]
    if args.h3d_substeps is None:
        args.h3d_substeps = 1
    if args.max_step is None:
        args.max_step = 2 * args.step
    return args


def _weak_zone(text: str):
    if text.strip().lower() == "none":
        return None
    try:
        x, y, r = (float(v) for v in text.split(","))
    except ValueError:
        raise ValueError(f"weak_zone = {text!r} is not allowed: give X,Y,R in mm, or "
                         "'none'") from None
    return x, y, r


def check_arguments(args, comm) -> str | None:
    """Every option checked before any work; the first error, the same on every rank."""
    error = None
    try:
        def check(ok, name, value, unit, rule):
            if not (isinstance(value, int | float) and math.isfinite(value) and ok):
                raise ValueError(f"{name} = {value!r}{unit} is not allowed: it must be {rule}")

        check(args.D >= 0, "D", args.D, " N", "finite and >= 0 (0: no regularisation)")
        check(args.penalty >= 0, "penalty", args.penalty, " Pa", "finite and >= 0")
        check(args.p0 > 0, "p0", args.p0, " kPa", "finite and > 0")
        check(args.nx >= 1, "nx", args.nx, "", "an integer >= 1")
        check(args.width > 0, "width", args.width, " mm", "finite and > 0")
        check(args.height > 0, "height", args.height, " mm", "finite and > 0")
        check(0 < args.final_strain <= 50, "final_strain", args.final_strain, " %",
              "in (0, 50] %")
        check(0 < args.step <= args.final_strain, "step", args.step, " %",
              "> 0 and <= final_strain")
        check(args.max_step >= args.step, "max_step", args.max_step, " %", ">= step")
        check(0 < args.min_step <= args.step, "min_step", args.min_step, " %",
              "> 0 and <= step")
        check(args.weak_prestrain > 0, "weak_prestrain", args.weak_prestrain, " %", "> 0")
        check(args.write_every >= 0, "write_every", args.write_every, "", "an integer >= 0")
        parameters_from_cli(args)
        width, height = args.width, args.height
        if comm.rank == 0 and args.mesh is not None:
            from h3d_fenicsx.fem.biaxial import msh_dimension

            dim = msh_dimension(args.mesh)
            if dim != 2:
                raise ValueError(f"mesh = {str(args.mesh)!r} is not allowed: its dimension is "
                                 f"{dim}, the plane-strain specimen needs a 2D mesh")
        zone = _weak_zone(args.weak_zone)
        if zone is not None and args.mesh is None:  # a given mesh: checked once read
            x, y, r = zone
            if not (r > 0 and 0 <= x <= width and 0 <= y <= height):
                raise ValueError(f"weak_zone = {args.weak_zone!r} is not allowed: its centre "
                                 f"must lie in the specimen [0, {width:g}] x [0, {height:g}] "
                                 "mm and its radius be > 0")
        if comm.rank == 0:
            check_writable_folder(args.output, f"output = {str(args.output)!r}")
    except (ValueError, DriverError) as exc:
        error = str(exc)
    return next((e for e in comm.allgather(error) if e is not None), None)


def picture(points, values, band, path: Path, title: str) -> None:
    """The deviatoric strain of the cells (at their midpoints) and the band's centre line."""
    try:
        import matplotlib
    except ImportError:
        return  # the numbers are in band.json
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, ax = plt.subplots(figsize=(3.6, 6))
    tri = ax.tripcolor(1e3 * points[:, 0], 1e3 * points[:, 1], values, shading="gouraud")
    t = np.radians(band.angle_deg)
    n, d = np.array([-np.sin(t), np.cos(t)]), np.array([np.cos(t), np.sin(t)])
    line = band.offset * n[:, None] + d[:, None] * np.array([-0.2, 0.2])
    ax.plot(1e3 * line[0], 1e3 * line[1], "w--", lw=1)
    ax.set(xlim=(1e3 * points[:, 0].min(), 1e3 * points[:, 0].max()),
           ylim=(1e3 * points[:, 1].min(), 1e3 * points[:, 1].max()), aspect="equal",
           xlabel="x1 (mm)", ylabel="x2 (mm)", title=title)
    fig.colorbar(tri, ax=ax, label="accumulated deviatoric strain")
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)


def measure(spec, args) -> dict:
    """The band of the last committed state (h3d_fenicsx.fem.band)."""
    from h3d_fenicsx.fem.band import deviatoric_strain_cells, measure_band

    points, values = deviatoric_strain_cells(spec.mesh, spec.disp(spec.w))
    # Bins of the mesh size: the side of a right triangle of the mean cell area.
    h = math.sqrt(2.0 * spec.area / len(values))
    band = measure_band(points, values, h)
    if spec.comm.rank == 0:
        picture(points, values, band, args.output / "eps_d.png",
                f"D = {args.D:g} N, {len(values)} cells")
    return {"D_N": args.D, "nx": args.nx, "cells": int(len(values)),
            "band_angle_deg": band.angle_deg, "band_width_mm": 1e3 * band.width,
            "band_offset_mm": 1e3 * band.offset, "peak_eps_d": band.peak,
            "median_eps_d": band.base, "band_found": band.found}


def main(argv=None) -> int:
    comm = MPI.COMM_WORLD

    def log(*a):
        if comm.rank == 0:
            print(*a, flush=True)

    args = parse_arguments(argv)
    error = check_arguments(args, comm)
    if error is not None:
        log(f"error: {error}")
        return 2

    import numpy as np

    from h3d_fenicsx.fem import biaxial
    from h3d_fenicsx.fem.output import FieldWriter
    from h3d_fenicsx.fem.solver import StepFailure
    from h3d_fenicsx.law.h3d import H3DMaterial
    from h3d_fenicsx.point.drivers import isotropic_compression
    from h3d_fenicsx.point.plane_strain import presheared_state

    t0 = time.perf_counter()
    p0 = args.p0 * 1e3
    material = H3DMaterial(parameters_from_cli(args))
    iso = isotropic_compression(material, p0, 20, axis="x2")
    zone = _weak_zone(args.weak_zone)
    weak = (presheared_state(material, iso.state, p0, args.weak_prestrain / 100,
                             strain=iso.end_strain) if zone is not None else None)
    mesh, width, height = None, args.width / 1e3, args.height / 1e3
    if args.mesh is not None:
        mesh, width, height = biaxial.read_rectangle(args.mesh, comm)
    settings = biaxial.BiaxialSettings(
        width=width, height=height, nx=args.nx, ny=2 * args.nx, diagonal=args.diagonal,
        confining_pressure=p0, final_axial_strain=args.final_strain / 100,
        axial_step=args.step / 100, max_axial_step=args.max_step / 100,
        min_axial_step=args.min_step / 100, step_growth=1.5, D=args.D, penalty=args.penalty)

    def initial_state(spec):
        states = np.repeat(iso.state, spec.operator.n_points, axis=0)
        if zone is not None:
            x, y, r = (v / 1e3 for v in zone)
            inside = spec.points_in_disc((x, y), r)
            n_weak = comm.allreduce(int(inside[: spec.operator.n_owned_points].sum()))
            if n_weak == 0:
                raise ValueError(f"weak_zone = {args.weak_zone!r} holds no cell midpoint of "
                                 "the mesh: make it larger or refine the mesh")
            states[inside] = weak[0]
            buckled = material.quantities(weak)["buckled_fraction"][0]
            log(f"weaker zone: {n_weak} points, {100 * buckled:.1f} % of their "
                "meso-structures buckled by the pre-shear")
        cells = spec.mesh.topology.index_map(2).size_global
        points = comm.allreduce(spec.operator.n_owned_points)
        how = f"second gradient D = {args.D:g} N" if spec.mixed else "plain (D = 0)"
        log(f"{cells} triangles, {points} points, unknowns {spec.counts}, {how}, "
            f"{comm.size} rank(s)")
        return states

    out = args.output
    state = {"writer": None, "u": None, "rows": 0}

    def on_row(row, spec):
        if state["writer"] is None:
            state["u"] = spec.displacement()
            state["writer"] = FieldWriter(out / "fields.xdmf", spec.operator, state["u"])
        state["rows"] += 1
        step = int(row["step"])
        if step == 0 or (args.write_every and step % args.write_every == 0):
            write_fields(spec, row)

    def write_fields(spec, row):
        if spec.mixed:
            state["u"].x.array[:] = spec.displacement().x.array
        state["writer"].write(row["eps_a"])

    status = 0
    try:
        history, spec, _ = biaxial.run_biaxial(comm, settings, material, initial_state,
                                               log=log, mesh=mesh, on_row=on_row)
    except StepFailure as exc:
        log(f"the run collapsed: {exc}")
        history, spec, status = exc.history, exc.specimen, 1
    except ValueError as exc:
        log(f"error: {exc}")
        return 2
    if spec is not None and state["writer"] is not None:
        write_fields(spec, {"eps_a": history["eps_a"][-1]})
    if state["writer"] is not None:
        state["writer"].close()
    biaxial.write_csv(out / "history.csv", history, comm)
    fd = {"top_displacement_mm": 1e3 * history["top_displacement"],
          "force_N_per_m": history["force"], "eps_a": history["eps_a"], "q_Pa": history["q"]}
    biaxial.write_csv(out / "force_displacement.csv", fd, comm)
    band = measure(spec, args)
    if comm.rank == 0:
        (out / "band.json").write_text(json.dumps(band, indent=2) + "\n")
    what = "band" if band["band_found"] else "no clear band; the sharpest line"
    log(f"{what}: angle {band['band_angle_deg']:.0f} deg from the x1 axis, width (FWHM of "
        f"eps_d) {band['band_width_mm']:.1f} mm, peak eps_d {band['peak_eps_d']:.4f} over "
        f"a median {band['median_eps_d']:.4f}")
    k = int(np.argmax(history["q"]))
    log(f"peak q {history['q'][k] / 1e3:.1f} kPa at eps_a {100 * history['eps_a'][k]:.2f} %, "
        f"last {history['q'][-1] / 1e3:.1f} kPa at {100 * history['eps_a'][-1]:.2f} %; "
        f"{time.perf_counter() - t0:.1f} s; results in {out}")
    return status


if __name__ == "__main__":
    sys.exit(main())
