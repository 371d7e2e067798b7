"""Plane-strain biaxial compression of a 3D-H specimen with a looser zone.

Run it (inside the image, from the project folder)::

    python demos/biaxial.py --quick                 # a coarse run past the peak (< 1 min)
    mpirun -n 2 python demos/biaxial.py             # the default run
    python demos/biaxial.py --help                  # every option

The specimen: 50 mm x 100 mm in plane strain, the confining
pressure as a traction on both sides, smooth rigid platens, the top platen displaced
down (:mod:`h3d_fenicsx.fem.biaxial`). With ``--D 0`` the plain displacement
formulation (P2); with ``--D > 0`` the local second-gradient mixed formulation
(:mod:`h3d_fenicsx.fem.second_gradient`: u P2, v P1, λ DG0; zero double forces on
the boundary).

The imperfection: a small *looser* zone, ``--imperfection X,Y,R,DE`` (mm; the disc
of centre (X, Y) and radius R, where e0 is larger by DE; default at the centre: a band
through it at 50-65 deg crosses the specimen from side to side without meeting the
platens, whereas from a zone on a side at mid-height it meets the smooth bottom platen
and reflects into a V), on top of the initial void
ratio field ``--e0-field`` (default uniform, the parameters' e0; or a seeded random
field, :mod:`h3d_fenicsx.fem.void_ratio_field`) and, on a gmsh ``--mesh``, the material
zones ``--zones TAG:E0,...`` (the cells of physical surface TAG at E0). Every
quadrature point starts stress-free at its own e0 (alpha0 of eq. 20) and is compressed
isotropically to p0 at the material point (:mod:`h3d_fenicsx.fem.initial_state`); the
looser points compress more, at the same stress, so the initial state is in equilibrium.

Writes in ``--output``: ``force_displacement.csv`` (top displacement in mm, platen
force in N per m of thickness, axial strain, q), ``history.csv`` (every column of
:func:`h3d_fenicsx.fem.biaxial.run_biaxial`), ``fields.xdmf/.h5`` (displacement,
stress and the law's per-point quantities as cell averages) and ``checkpoint/``
(every ``--checkpoint-minutes``, at the end and on SIGINT/SIGTERM/SIGUSR1; ``--restart
FOLDER`` continues a run from it, bit for bit: same options but the final strain, same
number of ranks). Exit status 0: done; 1: the run collapsed (outputs kept); 2: a bad
input (one line naming it, before any work); 3: interrupted (the command that continues
it is printed).

Also: ``force_displacement.png`` (the curve, its peak and twice the peak displacement
marked, and eps_v), ``history.png`` (q, eps_v, q/p and e against eps_a), ``fields_1.png``
.. ``fields_3.png`` (at a quarter, half and three quarters of
the final strain) and ``fields_end.png``: maps of the deviatoric strain, void ratio,
buckled and sliding fractions (cell averages; the band's centre line at the end);
``band.json``: the band's inclination and width (FWHM of the deviatoric strain across
it, :mod:`h3d_fenicsx.fem.band`) and the Coulomb, Roscoe and Arthur inclinations from
the law's mobilised friction and dilatancy angles at the peak
(:func:`h3d_fenicsx.fem.band.theory_angles`).
"""

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

from mpi4py import MPI

from h3d_fenicsx.cli import add_restart_arguments, check_writable_folder, parameters_from_cli
from h3d_fenicsx.law import parameters as h3d_parameters
from h3d_fenicsx.point.driver import DriverError

#: The default run and the --quick one (cells across the width, how squares are cut,
#: orientation set, axial strain increment and final strain in %). turned:8x8x8+sym (775
#: meso-structures) is coarse (its buckling comes in bursts) but affordable: the default
#: is the h/2 run of the mesh study (1600 triangles). The --quick mesh (h = 6.25 mm) is
#: the coarsest on which the band of the default D forms (about 14 mm, 2 cells across).
DEFAULTS = dict(nx=20, diagonal="right", orientations="turned:8x8x8+sym", step=0.1,
                final_strain=5.0)
QUICK = dict(nx=8, diagonal="right", orientations="turned:8x8x8+sym", step=0.1,
             final_strain=5.0)
#: The second-gradient modulus (N) chosen by the mesh study
#: (demos/report/biaxial_mesh_study.csv, README "Mesh study"): one band on h, h/2 and h/4,
#: 12.1 mm wide on h/2 (under a quarter of the specimen, 4.8 cells across); h/2 and h/4
#: agree to 2.35 % in force up to twice the peak displacement and 3.4 % in width.
#: D = 8 N gave a diffuse X wider than W/4, D = 5 N one band 14 mm wide.
DEFAULT_D = 3.5


def parse_arguments(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        description="Plane-strain biaxial compression by finite elements (3D-H law).",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--quick", action="store_true",
                        help=f"a quick, coarse run: {QUICK} unless given explicitly")
    parser.add_argument("--nx", type=int, default=None,
                        help=f"cells across the width (2 nx along) [default: {DEFAULTS['nx']}]")
    parser.add_argument("--diagonal", choices=["right", "left", "crossed"], default=None,
                        help="how each square of the grid is cut into triangles "
                             f"[default: {DEFAULTS['diagonal']}; --quick: {QUICK['diagonal']}]")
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
    parser.add_argument("--imperfection", default="25,50,8,0.05", metavar="X,Y,R,DE",
                        help="a looser zone: centre and radius (mm) of the disc where e0 "
                             "is larger by DE; 'none': no zone")
    parser.add_argument("--zones", default=None, metavar="TAG:E0[,TAG:E0...]",
                        help="material zones of a --mesh: the e0 of the cells of each "
                             "physical surface TAG (the --e0-field elsewhere)")
    parser.add_argument("--e0-field", default="uniform",
                        help="initial void ratio field: 'uniform' (the parameters' e0), "
                             "'uniform:E0', 'disc:X,Y,R,E0' or "
                             "'random:MEAN,STD,LENGTH[,SEED]' (lengths in mm)")
    parser.add_argument("--write-every", type=int, default=10, help="fields every N steps")
    add_restart_arguments(parser, "results/biaxial")
    h3d_parameters.add_arguments(parser)
    args = parser.parse_args(argv)
    if args.output is None:
        args.output = args.restart if args.restart is not None else Path("results/biaxial")
    preset = QUICK if args.quick else DEFAULTS
    for key in ("nx", "diagonal", "step", "final_strain"):
        if getattr(args, key) is None:
            setattr(args, key, preset[key])
    if args.h3d_orientations is None:
        args.h3d_orientations = preset["orientations"]
    if args.h3d_substeps is None:
        args.h3d_substeps = 1
    if args.max_step is None:
        args.max_step = 2 * args.step
    return args


def _imperfection(text: str):
    if text.strip().lower() == "none":
        return None
    try:
        x, y, r, de = (float(v) for v in text.split(","))
    except ValueError:
        raise ValueError(f"imperfection = {text!r} is not allowed: give X,Y,R,DE (mm, mm, "
                         "mm, void ratio), or 'none'") from None
    return x, y, r, de


def _zones(text):
    """``{tag: e0}`` of --zones (None: no zones)."""
    if text is None:
        return None
    try:
        pairs = [item.split(":") for item in text.split(",")]
        zones = {int(t): float(v) for t, v in pairs}
    except ValueError:
        raise ValueError(f"zones = {text!r} is not allowed: give TAG:E0[,TAG:E0...] with "
                         "integer tags") from None
    return zones


def _field(args):
    """e0(x) of the specimen: the --e0-field plus the looser zone of --imperfection."""
    from h3d_fenicsx.fem.void_ratio_field import parse_field

    base = parse_field(args.e0_field, parameters_from_cli(args).e0)
    zone = _imperfection(args.imperfection)
    if zone is None:
        return base
    x0, y0, r, de = (zone[0] / 1e3, zone[1] / 1e3, zone[2] / 1e3, zone[3])

    def field(x):
        inside = (x[:, 0] - x0) ** 2 + (x[:, 1] - y0) ** 2 <= r * r
        return base(x) + de * inside

    return field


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
        check(args.write_every >= 0, "write_every", args.write_every, "", "an integer >= 0")
        if args.checkpoint_every is not None:
            check(args.checkpoint_every >= 1, "checkpoint_every", args.checkpoint_every, "",
                  "an integer >= 1")
        check(args.checkpoint_minutes > 0, "checkpoint_minutes", args.checkpoint_minutes,
              " min", "> 0")
        parameters_from_cli(args)
        width, height = args.width, args.height
        if comm.rank == 0 and args.mesh is not None:
            from h3d_fenicsx.fem.biaxial import msh_dimension

            dim = msh_dimension(args.mesh)
            if dim != 2:
                raise ValueError(f"mesh = {str(args.mesh)!r} is not allowed: its dimension is "
                                 f"{dim}, the plane-strain specimen needs a 2D mesh")
        zone = _imperfection(args.imperfection)
        if zone is not None and args.mesh is None:  # a given mesh: checked once read
            x, y, r, de = zone
            if not (r > 0 and 0 <= x <= width and 0 <= y <= height):
                raise ValueError(f"imperfection = {args.imperfection!r} is not allowed: its "
                                 f"centre must lie in the specimen [0, {width:g}] x "
                                 f"[0, {height:g}] mm and its radius be > 0")
            check(math.isfinite(de), "imperfection DE", de, "", "finite")
        _field(args)
        if _zones(args.zones) is not None and args.mesh is None:
            raise ValueError(f"zones = {args.zones!r} is not allowed without --mesh: the "
                             "zones are the physical surfaces of a gmsh mesh")
        if comm.rank == 0:
            check_writable_folder(args.output, f"output = {str(args.output)!r}")
            if args.restart is not None:
                from h3d_fenicsx.fem.checkpoint import find_checkpoint, load_meta

                load_meta(find_checkpoint(args.restart))  # complete and readable
    except (ValueError, DriverError) as exc:
        error = str(exc)
    return next((e for e in comm.allgather(error) if e is not None), None)


#: The maps of the pictures: per-cell quantities of the law, and their labels.
MAPS = {"deviatoric_strain": "deviatoric strain eps_d", "void_ratio": "void ratio e",
        "buckled_fraction": "buckled fraction", "sliding_fraction": "sliding fraction"}


def pictures(spec, path: Path, title: str, band=None) -> None:
    """Maps of the deviatoric strain, void ratio, buckled and sliding fractions (cell
    averages) as one PNG, with the band's centre line if given."""
    import numpy as np

    from h3d_fenicsx.fem.output import gather_cell_fields
    from h3d_fenicsx.plotting import plot_cell_fields

    polygons, fields = gather_cell_fields(spec.operator)
    if spec.comm.rank != 0:
        return
    lines = []
    if band is not None:
        t = math.radians(band.angle_deg)
        n, d = np.array([-math.sin(t), math.cos(t)]), np.array([math.cos(t), math.sin(t)])
        lines = [band.offset * n + np.outer([-0.2, 0.2], d)]
    plot_cell_fields(path, polygons, {k: fields[k] for k in MAPS}, labels=MAPS, title=title,
                     lines=lines)


def quarter_pictures(out: Path, final: float):
    """An observer of the run (:class:`h3d_fenicsx.fem.loading.Observer`): the maps at a
    quarter, half and three quarters of the final strain (``fields_1.png`` ..
    ``fields_3.png``), also across a restart (those passed before are not drawn again)."""
    from h3d_fenicsx.fem.loading import Observer

    class Pictures(Observer):
        def start(self, run):
            eps_a = run.rows[-1]["eps_a"]
            self.next = sum(eps_a / final >= k / 4 - 1e-9 for k in (1, 2, 3))

        def row(self, run, row, info):
            while self.next < 3 and row["eps_a"] / final >= (self.next + 1) / 4 - 1e-9:
                self.next += 1
                pictures(run.specimen, out / f"fields_{self.next}.png",
                         f"eps_a = {100 * row['eps_a']:.2f} %, q = {row['q'] / 1e3:.0f} kPa")

    return Pictures()


def measure(spec, args) -> tuple[dict, object]:
    """The band of the last committed state (h3d_fenicsx.fem.band)."""
    from h3d_fenicsx.fem.band import deviatoric_strain_cells, measure_band

    points, values = deviatoric_strain_cells(spec.mesh, spec.disp(spec.w))
    # Bins of the mesh size: the side of a right triangle of the mean cell area.
    h = math.sqrt(2.0 * spec.area / len(values))
    band = measure_band(points, values, h)
    return {"D_N": args.D, "nx": args.nx, "cells": int(len(values)), "h_mm": 1e3 * h,
            "band_angle_deg": band.angle_deg, "band_width_mm": 1e3 * band.width,
            "band_offset_mm": 1e3 * band.offset, "peak_eps_d": band.peak,
            "median_eps_d": band.base, "band_found": band.found}, band


def plot_curves(out: Path, history: dict, comm) -> None:
    """``force_displacement.png`` (the platen force against the top displacement, the peak
    and twice its displacement marked; eps_v against eps_a) and ``history.png`` (q, eps_v,
    q/p, e against eps_a; q-p; e-log p)."""
    from h3d_fenicsx.fem.output import plot_history

    if comm.rank != 0 or len(history["eps_a"]) < 2:
        return
    import matplotlib
    import numpy as np

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    u, f = 1e3 * history["top_displacement"], history["force"] / 1e3
    k = int(np.argmax(f))
    fig, (a, b) = plt.subplots(1, 2, figsize=(9, 3.6))
    a.plot(u, f, "o-", ms=2)
    a.plot(u[k], f[k], "v", color="C3", label=f"peak {f[k]:.1f} kN/m at {u[k]:.2f} mm")
    a.axvline(2 * u[k], color="C3", ls=":", lw=1, label="twice the peak displacement")
    a.set(xlabel="top displacement (mm)", ylabel="platen force (kN per m)")
    a.legend(fontsize=7)
    b.plot(100 * history["eps_a"], 100 * history["eps_v"], "o-", ms=2)
    b.set(xlabel="axial strain eps_a (%)", ylabel="volumetric strain eps_v (%, contraction > 0)")
    fig.tight_layout()
    fig.savefig(out / "force_displacement.png", dpi=120)
    plt.close(fig)
    plot_history(out / "history.png", history, title="plane-strain biaxial compression")


def write_curve(out: Path, history: dict, comm) -> None:
    """``force_displacement.csv`` (mm, N per m of thickness)."""
    from h3d_fenicsx.fem.biaxial import write_csv

    fd = {"top_displacement_mm": 1e3 * history["top_displacement"],
          "force_N_per_m": history["force"], "eps_a": history["eps_a"], "q_Pa": history["q"]}
    write_csv(out / "force_displacement.csv", fd, comm)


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
    from h3d_fenicsx.fem.checkpoint import CheckpointError
    from h3d_fenicsx.fem.initial_state import preloaded_states, zone_field
    from h3d_fenicsx.fem.loading import Fields, HistoryCSV
    from h3d_fenicsx.fem.output import file_sha256
    from h3d_fenicsx.fem.run_control import RunInterrupted, continue_command
    from h3d_fenicsx.fem.solver import StepFailure
    from h3d_fenicsx.law.h3d import H3DMaterial

    t0 = time.perf_counter()
    p0 = args.p0 * 1e3
    material = H3DMaterial(parameters_from_cli(args))
    field = _field(args)
    zone = _imperfection(args.imperfection)
    mesh, width, height = None, args.width / 1e3, args.height / 1e3
    if args.mesh is not None:
        mesh, width, height, cell_tags = biaxial.read_rectangle(args.mesh, comm,
                                                                with_cell_tags=True)
    settings = biaxial.BiaxialSettings(
        width=width, height=height, nx=args.nx, ny=2 * args.nx, diagonal=args.diagonal,
        confining_pressure=p0, final_axial_strain=args.final_strain / 100,
        axial_step=args.step / 100, max_axial_step=args.max_step / 100,
        min_axial_step=args.min_step / 100, step_growth=1.5, D=args.D, penalty=args.penalty)

    def initial_state(spec):
        e0_field = field
        if args.zones is not None:
            e0_field = zone_field(spec.operator, cell_tags, _zones(args.zones), field)
        states = preloaded_states(spec.operator, e0_field, p0, 20, axis="x2")
        e0 = material.initial_void_ratio(states)[: spec.operator.n_owned_points]
        if zone is not None:
            x = spec.operator.point_coordinates()[: spec.operator.n_owned_points]
            x0, y0, r = (v / 1e3 for v in zone[:3])
            inside = (x[:, 0] - x0) ** 2 + (x[:, 1] - y0) ** 2 <= r * r
            n_loose = comm.allreduce(int(inside.sum()))
            if n_loose == 0:
                raise ValueError(f"imperfection = {args.imperfection!r} holds no quadrature "
                                 "point of the mesh: make it larger or refine the mesh")
            log(f"looser zone: {n_loose} points at e0 + {zone[3]:g}")
        lo, hi = comm.allreduce(e0.min(), op=MPI.MIN), comm.allreduce(e0.max(), op=MPI.MAX)
        log(f"initial void ratio from {lo:.4f} to {hi:.4f} ({args.e0_field})")
        cells = spec.mesh.topology.index_map(2).size_global
        points = comm.allreduce(spec.operator.n_owned_points)
        how = f"second gradient D = {args.D:g} N" if spec.mixed else "plain (D = 0)"
        log(f"{cells} triangles, {points} points, unknowns {spec.counts}, {how}, "
            f"{comm.size} rank(s)")
        return states

    out = args.output
    hook = os.environ.get("H3D_TEST_INTERRUPT_AT_STEP")  # test hook: as if SIGTERM came
    observers = [HistoryCSV(out / "history.csv"), Fields(out, args.write_every),
                 quarter_pictures(out, settings.final_axial_strain)]

    # What a continued run must share with its checkpoint, besides the settings and law.
    initial = {"imperfection": args.imperfection, "e0_field": args.e0_field,
               "zones": args.zones,
               "mesh_sha256": file_sha256(args.mesh) if args.mesh is not None else None}
    status = 0
    try:
        history, spec, _ = biaxial.run_biaxial(
            comm, settings, material, initial_state, log=log, mesh=mesh, observers=observers,
            checkpoints=out, restart=args.restart, checkpoint_every=args.checkpoint_every,
            checkpoint_wall_s=60.0 * args.checkpoint_minutes, key_extra=initial,
            interrupt_at_step=int(hook) if hook else None)
    except StepFailure as exc:
        log(f"the run collapsed: {exc}")
        history, spec, status = exc.history, exc.specimen, 1
    except RunInterrupted as exc:
        write_curve(out, exc.history, comm)
        command = continue_command(sys.argv[1:], out, comm.size, sys.argv[0])
        log(f"interrupted: {exc}; checkpoint in {exc.checkpoint}\ncontinue with: {command}")
        return 3
    except ValueError as exc:  # an e0 field outside the domain (checked collectively), or
        # a checkpoint of another run (CheckpointError)
        what = "cannot continue from " + repr(str(args.restart)) + ": " if isinstance(
            exc, CheckpointError) else ""
        log(f"error: {what}{exc}")
        from petsc4py import PETSc

        PETSc.Options()["options_left"] = "0"  # the solver never ran: no "Option left" lines
        return 2
    write_curve(out, history, comm)
    plot_curves(out, history, comm)
    band, line = measure(spec, args)
    from h3d_fenicsx.fem.band import theory_angles

    angles = theory_angles(history, p0)
    band.update(angles)
    pictures(spec, out / "fields_end.png",
             f"eps_a = {100 * history['eps_a'][-1]:.2f} %, D = {args.D:g} N", band=line)
    if comm.rank == 0:
        (out / "band.json").write_text(json.dumps(band, indent=2) + "\n")
    what = "band" if band["band_found"] else "no clear band; the sharpest line"
    incl = min(band["band_angle_deg"], 180.0 - band["band_angle_deg"])
    log(f"{what}: inclination {incl:.0f} deg from the x1 axis, width (FWHM of eps_d) "
        f"{band['band_width_mm']:.1f} mm, peak eps_d {band['peak_eps_d']:.4f} over a median "
        f"{band['median_eps_d']:.4f}")
    log(f"at the peak: phi {angles['phi_peak_deg']:.1f} deg, psi {angles['psi_peak_deg']:.1f} "
        f"deg: Coulomb {angles['coulomb_deg']:.1f}, Roscoe {angles['roscoe_deg']:.1f}, Arthur "
        f"{angles['arthur_deg']:.1f} deg")
    k = int(np.argmax(history["q"]))
    log(f"peak q {history['q'][k] / 1e3:.1f} kPa at eps_a {100 * history['eps_a'][k]:.2f} %, "
        f"last {history['q'][-1] / 1e3:.1f} kPa at {100 * history['eps_a'][-1]:.2f} %; "
        f"{time.perf_counter() - t0:.1f} s; results in {out}")
    return status


if __name__ == "__main__":
    sys.exit(main())
