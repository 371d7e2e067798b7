"""A rigid, rough strip footing pushed into a 3D-H layer (plane strain, half domain).

Run it (inside the image, from the project folder)::

    python demos/footing.py --quick                 # a coarse, short run (< 1 min)
    mpirun -n 2 python demos/footing.py             # the default run
    mpirun -n 2 python demos/footing.py --mesh-study   # three meshes, the limit load
    python demos/footing.py --help                  # every option

The model (:mod:`h3d_fenicsx.fem.footing`): a footing of width B
on the surface of a weightless layer under a surcharge q0, so that the initial state
is uniform (every point at the isotropic state p = q0 of a material-point isotropic
compression). Half domain by symmetry, ``[0, L] x [-H, 0]`` with L = 10 B and H = 5 B
by default (the Prandtl mechanism for phi = 40 deg reaches the surface 8 B from the
footing's edge), rollers on both sides, a fixed bottom, the footing rigid and rough
(``u_1 = 0``, ``u_2 = -s``), the surcharge as a traction on the rest of the surface.
The mesh: squares of side h = B / (2 n) over ``[0, B] x [-B, 0]`` (n = ``--cells-under``
across the half footing), growing by ``--growth`` outside, each cut into four triangles.

Regularisation: the local second-gradient mixed formulation with ``--D`` (N); its
internal length is about sqrt(D / E_t); the default D = 100 N (B / 0.1 m)^2 keeps it
the same fraction of B for any B (a weightless layer has no other length, so the
response in s / B and pressure / q0 then does not depend on B). ``--D 0``: the plain
displacement formulation.

The limit load is the largest footing pressure up to a settlement of 0.1 B (of
``--final-settlement``, if less). It is compared with Prandtl's bearing capacity
q_ult = q0 N_q, N_q = exp(pi tan phi) tan^2(45 deg + phi / 2), for the law's peak and
large-strain friction angles in plane strain, from a drained plane-strain biaxial
test at the material point at p0 = q0 (to 20 % axial strain; the large-strain angle
is the mean over its last quarter).

Writes in ``--output``: ``load_settlement.csv`` (settlement in mm, s/B, pressure in
kPa, force in N per m of the whole footing), ``history.csv`` (every column of
:func:`h3d_fenicsx.fem.footing.run_footing`), ``fields.xdmf/.h5`` (displacement,
stress and the law's per-point quantities as cell averages), ``eps_d.png`` and
``void_ratio.png`` (the end state near the footing), ``load_settlement.png`` and
``summary.json`` (the limit load, the friction angles, the Prandtl values and where
the limit load falls). ``--mesh-study`` runs three meshes (n = 2, 4, 8 unless
``--cells-under`` is given, as the finest) and writes ``mesh_study.csv``.

Long runs: ``checkpoint/`` is written every ``--checkpoint-minutes`` (or
``--checkpoint-every`` steps), at the end and on SIGINT/SIGTERM/SIGUSR1; ``--restart
FOLDER`` continues a run from it (same options but the final settlement, same number of
ranks; not with ``--mesh-study``). Exit status 0: done; 1: the run diverged (outputs
kept); 2: a bad input (one line naming it, before any work), or a checkpoint of another
run; 3: interrupted (the command that continues it is printed).
"""

import argparse
import gc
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

#: The default run and the --quick one: cells across the half footing, orientation set,
#: settlement step and final settlement (% of B).
DEFAULTS = dict(cells_under=4, orientations="turned:8x8x8+sym", step=0.25, final=10.0)
QUICK = dict(cells_under=2, orientations="turned:8x8x8+sym", step=0.5, final=3.0)
#: The second-gradient modulus (N) for B = 0.1 m (that of demos/biaxial.py), scaled by B^2.
DEFAULT_D = 100.0
REFERENCE_B = 0.1
#: The limit load is the maximum up to this settlement (fraction of B).
LIMIT_SETTLEMENT = 0.1


def parse_arguments(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        description="A rigid rough strip footing on a 3D-H layer (plane strain, FE).",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--quick", action="store_true",
                        help=f"a quick, coarse run: {QUICK} unless given explicitly")
    parser.add_argument("--B", type=float, default=0.1, help="footing width B (m)")
    parser.add_argument("--length", type=float, default=10.0,
                        help="half domain width L from the axis (in B)")
    parser.add_argument("--depth", type=float, default=5.0, help="layer depth H (in B)")
    parser.add_argument("--cells-under", type=int, default=None,
                        help=f"cells across the half footing (h = B / 2n) [default: "
                             f"{DEFAULTS['cells_under']}]")
    parser.add_argument("--growth", type=float, default=1.3,
                        help="size ratio of neighbouring cells away from the footing")
    parser.add_argument("--diagonal", choices=["right", "left", "crossed"], default="crossed",
                        help="how each grid cell is cut into triangles")
    parser.add_argument("--mesh", type=Path, default=None,
                        help="a 2D gmsh mesh of the half domain [0, L] x [-H, 0] instead of the "
                             "graded one (L, H from the mesh; it needs a vertex at (B/2, 0))")
    parser.add_argument("--q0", type=float, default=100.0, help="surcharge q0 (kPa)")
    parser.add_argument("--D", type=float, default=None,
                        help="second-gradient modulus (N); 0: the plain formulation "
                             f"[default: {DEFAULT_D:g} N x (B / {REFERENCE_B:g} m)^2]")
    parser.add_argument("--penalty", type=float, default=0.0,
                        help="penalty r (Pa) on grad u - v (second gradient only)")
    parser.add_argument("--final-settlement", type=float, default=None,
                        help=f"final settlement (%% of B) [default: {DEFAULTS['final']}]")
    parser.add_argument("--step", type=float, default=None,
                        help=f"settlement increment (%% of B) [default: {DEFAULTS['step']}]")
    parser.add_argument("--max-step", type=float, default=None,
                        help="largest settlement increment (%% of B) [default: --step]")
    parser.add_argument("--min-step", type=float, default=1e-3,
                        help="smallest settlement increment before giving up (%% of B)")
    parser.add_argument("--write-every", type=int, default=10, help="fields every N steps")
    parser.add_argument("--mesh-study", action="store_true",
                        help="three meshes (n/4, n/2, n cells under the half footing)")
    add_restart_arguments(parser, "results/footing")
    h3d_parameters.add_arguments(parser)
    args = parser.parse_args(argv)
    if args.output is None:
        args.output = args.restart if args.restart is not None else Path("results/footing")
    preset = QUICK if args.quick else DEFAULTS
    if args.cells_under is None:
        args.cells_under = preset["cells_under"] * (2 if args.mesh_study else 1)
    if args.step is None:
        args.step = preset["step"]
    if args.final_settlement is None:
        args.final_settlement = preset["final"]
    if args.h3d_orientations is None:
        args.h3d_orientations = preset["orientations"]
    if args.h3d_substeps is None:
        args.h3d_substeps = 1
    if args.max_step is None:
        args.max_step = args.step
    if args.D is None and math.isfinite(args.B):
        args.D = DEFAULT_D * (args.B / REFERENCE_B) ** 2
    return args


def check_arguments(args, comm) -> str | None:
    """Every option checked before any work; the first error, the same on every rank."""
    error = None
    try:
        def check(ok, name, value, unit, rule):
            if not (isinstance(value, int | float) and math.isfinite(value) and ok):
                raise ValueError(f"{name} = {value!r}{unit} is not allowed: it must be {rule}")

        check(args.B > 0, "B", args.B, " m", "finite and > 0")
        check(args.D >= 0, "D", args.D, " N", "finite and >= 0 (0: no regularisation)")
        check(args.penalty >= 0, "penalty", args.penalty, " Pa", "finite and >= 0")
        check(args.q0 > 0, "q0", args.q0, " kPa", "finite and > 0")
        check(args.length >= 0.5, "length", args.length, " B", "finite and >= 0.5 (B / 2)")
        check(args.depth > 0, "depth", args.depth, " B", "finite and > 0")
        check(args.cells_under >= (4 if args.mesh_study else 1), "cells_under",
              args.cells_under, "", "an integer >= 1 (>= 4 with --mesh-study)")
        check(1 <= args.growth <= 3, "growth", args.growth, "", "in [1, 3]")
        check(0 < args.final_settlement <= 50, "final_settlement", args.final_settlement,
              " %", "in (0, 50] % of B")
        check(0 < args.step <= args.final_settlement, "step", args.step, " %",
              "> 0 and <= final_settlement")
        check(args.max_step >= args.step, "max_step", args.max_step, " %", ">= step")
        check(0 < args.min_step <= args.step, "min_step", args.min_step, " %",
              "> 0 and <= step")
        check(args.write_every >= 0, "write_every", args.write_every, "", "an integer >= 0")
        if args.checkpoint_every is not None:
            check(args.checkpoint_every >= 1, "checkpoint_every", args.checkpoint_every, "",
                  "an integer >= 1")
        check(args.checkpoint_minutes > 0, "checkpoint_minutes", args.checkpoint_minutes,
              " min", "> 0")
        if args.restart is not None and args.mesh_study:
            raise ValueError(f"restart = {str(args.restart)!r} is not allowed with "
                             "--mesh-study: continue one mesh's run without it")
        parameters_from_cli(args)
        if comm.rank == 0 and args.mesh is not None:
            from h3d_fenicsx.fem.biaxial import msh_dimension

            dim = msh_dimension(args.mesh)
            if dim != 2:
                raise ValueError(f"mesh = {str(args.mesh)!r} is not allowed: its dimension is "
                                 f"{dim}, the plane-strain footing needs a 2D mesh")
        if args.mesh is not None and args.mesh_study:
            raise ValueError(f"mesh = {str(args.mesh)!r} is not allowed with --mesh-study: "
                             "it must be left out (the study makes its own meshes)")
        if comm.rank == 0:
            check_writable_folder(args.output, f"output = {str(args.output)!r}")
            if args.restart is not None:
                from h3d_fenicsx.fem.checkpoint import find_checkpoint, load_meta

                load_meta(find_checkpoint(args.restart))  # complete and readable
    except (ValueError, DriverError) as exc:
        error = str(exc)
    return next((e for e in comm.allgather(error) if e is not None), None)


def pictures(model, args, out: Path) -> None:
    """The deviatoric strain and the void ratio of the cells near the footing (PNG)."""
    from h3d_fenicsx.fem.band import deviatoric_strain_cells

    _, eps_d = deviatoric_strain_cells(model.mesh, model.disp(model.w))
    triangles, void = model.cell_values("void_ratio")
    if model.comm.rank != 0:
        return
    try:
        import matplotlib
    except ImportError:
        return
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    b = args.B
    xy = triangles.reshape(-1, 2) / b
    tri = np.arange(len(xy)).reshape(-1, 3)
    for name, values, label in (("eps_d", eps_d, "accumulated deviatoric strain"),
                                ("void_ratio", void, "void ratio")):
        fig, ax = plt.subplots(figsize=(7, 3.6))
        image = ax.tripcolor(xy[:, 0], xy[:, 1], tri, facecolors=values, cmap="viridis")
        ax.plot([0, 0.5], [0, 0], color="k", lw=4)
        ax.set(xlim=(0, min(4.0, args.length)), ylim=(-min(2.0, args.depth), 0),
               aspect="equal", xlabel="x / B", ylabel="y / B",
               title=f"{label}, s/B = {100 * model.last_s_over_B:.1f} %, "
                     f"{model.n_cells} triangles")
        fig.colorbar(image, ax=ax, label=label, shrink=0.8)
        fig.savefig(out / f"{name}.png", dpi=120, bbox_inches="tight")
        plt.close(fig)


def plot_curve(history, summary, out: Path) -> None:
    try:
        import matplotlib
    except ImportError:
        return
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.6))
    ax.plot(100 * history["s_over_B"], history["pressure"] / 1e3, "o-", ms=3, label="FE")
    lim = summary["limit_load_kPa"]
    ax.axhline(lim, color="C0", ls=":", lw=1, label=f"limit load {lim:.0f} kPa")
    for key, colour in (("large_strain", "C2"), ("peak", "C3")):
        p = summary["prandtl"][key]
        if p["q_ult_kPa"] < 3 * lim:
            ax.axhline(p["q_ult_kPa"], color=colour, ls="--", lw=1,
                       label=f"Prandtl, phi {key.replace('_', ' ')} {p['phi_deg']:.1f} deg")
    ax.set(xlabel="settlement s / B (%)", ylabel="footing pressure (kPa)")
    ax.legend(fontsize=7)
    fig.savefig(out / "load_settlement.png", dpi=120, bbox_inches="tight")
    plt.close(fig)


def friction_angles(material, iso, q0, comm) -> dict:
    """The law's plane-strain friction angles at q0 (rank 0, broadcast)."""
    from h3d_fenicsx.fem.footing import plane_strain_friction_angles, prandtl_nq

    result, error = None, None
    if comm.rank == 0:
        try:
            angles = plane_strain_friction_angles(material, iso.state, q0,
                                                  strain=iso.end_strain)
            result = {"angles": angles}
            for key, phi in (("peak", angles["phi_peak_deg"]),
                             ("large_strain", angles["phi_large_deg"])):
                nq = prandtl_nq(phi)
                result[key] = {"phi_deg": phi, "N_q": nq, "q_ult_kPa": q0 * nq / 1e3}
        except DriverError as exc:
            error = str(exc)
    result, error = comm.bcast((result, error), root=0)
    if error is not None:
        raise DriverError(f"the material-point plane-strain test failed: {error}")
    return result


def one_run(args, comm, log, material, iso, cells_under, out: Path, mesh=None,
            length=None, depth=None):
    """One footing run; returns ``(history, model, status)`` and writes its outputs."""
    from h3d_fenicsx.fem import footing
    from h3d_fenicsx.fem.biaxial import write_csv
    from h3d_fenicsx.fem.loading import Fields, HistoryCSV
    from h3d_fenicsx.fem.output import file_sha256
    from h3d_fenicsx.fem.solver import StepFailure

    b = args.B
    settings = footing.FootingSettings(
        footing_width=b, length=length if length is not None else args.length * b,
        depth=depth if depth is not None else args.depth * b, cells_under=cells_under,
        growth=args.growth, diagonal=args.diagonal, surcharge=args.q0 * 1e3,
        final_settlement=args.final_settlement / 100, settlement_step=args.step / 100,
        max_settlement_step=args.max_step / 100, min_settlement_step=args.min_step / 100,
        step_growth=1.5, D=args.D, penalty=args.penalty)

    def on_start(model):
        points = comm.allreduce(model.operator.n_owned_points)
        how = f"second gradient D = {args.D:g} N" if model.mixed else "plain (D = 0)"
        log(f"{model.n_cells} triangles (h = {1e3 * settings.h:.2f} mm under the footing), "
            f"{points} points, unknowns {model.counts}, {how}, {comm.size} rank(s)")

    hook = os.environ.get("H3D_TEST_INTERRUPT_AT_STEP")  # test hook: as if SIGTERM came
    status = 0
    try:
        history, model, _ = footing.run_footing(
            comm, settings, material, iso.state, log=log, mesh=mesh,
            observers=[HistoryCSV(out / "history.csv"), Fields(out, args.write_every)],
            on_start=on_start, checkpoints=out, restart=args.restart,
            checkpoint_every=args.checkpoint_every,
            checkpoint_wall_s=60.0 * args.checkpoint_minutes,
            key_extra={"mesh_sha256": file_sha256(args.mesh) if args.mesh else None},
            interrupt_at_step=int(hook) if hook else None)
    except StepFailure as exc:
        log(f"the run diverged: {exc}")
        history, model, status = getattr(exc, "history", None), getattr(exc, "specimen",
                                                                         None), 1
        if history is None:
            raise
    model.last_s_over_B = history["s_over_B"][-1]
    curve = {"settlement_mm": 1e3 * history["settlement"], "s_over_B": history["s_over_B"],
             "pressure_kPa": history["pressure"] / 1e3, "force_N_per_m": history["force"]}
    write_csv(out / "load_settlement.csv", curve, comm)
    pictures(model, args, out)
    return history, model, status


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

    from h3d_fenicsx.fem import footing
    from h3d_fenicsx.law.h3d import H3DMaterial
    from h3d_fenicsx.point.laboratory import isotropic_compression

    if comm.size > 1:
        # Destroying a parallel PETSc object is collective, and the cyclic garbage
        # collector runs at moments that differ between ranks: off, and run on every
        # rank at the same points (collective_collect). Without it the mesh study's
        # earlier models were freed out of step and the ranks hung (seen).
        gc.disable()
    t0 = time.perf_counter()
    q0 = args.q0 * 1e3
    material = H3DMaterial(parameters_from_cli(args))
    iso = isotropic_compression(material, q0, 20, axis="x2")
    if "failed" in iso.meta:
        log(f"error: q0 = {args.q0!r} kPa is not allowed: the isotropic compression to it "
            f"failed ({iso.meta['failed']})")
        return 2
    prandtl = friction_angles(material, iso, q0, comm)
    angles = prandtl.pop("angles")
    log(f"plane strain at p0 = {args.q0:g} kPa ({args.h3d_orientations}): peak phi "
        f"{angles['phi_peak_deg']:.1f} deg (at {100 * angles['eps_a_peak']:.1f} %), "
        f"large-strain phi {angles['phi_large_deg']:.1f} deg; Prandtl q_ult = "
        f"{prandtl['peak']['q_ult_kPa']:.0f} and {prandtl['large_strain']['q_ult_kPa']:.0f} kPa")
    out = args.output
    up_to = min(LIMIT_SETTLEMENT, args.final_settlement / 100)

    from h3d_fenicsx.fem.checkpoint import CheckpointError
    from h3d_fenicsx.fem.run_control import RunInterrupted, continue_command

    if args.mesh_study:
        try:
            return mesh_study(args, comm, log, material, iso, prandtl, angles, up_to, t0)
        except RunInterrupted as exc:  # each mesh's run can be continued on its own
            log(f"interrupted: {exc}; checkpoint in {exc.checkpoint}")
            return 3

    mesh, length, depth = None, None, None
    if args.mesh is not None:
        try:
            mesh, length, depth = footing.read_half_domain(args.mesh, comm)
        except ValueError as exc:
            log(f"error: {exc}")
            return 2
    from h3d_fenicsx.fem.solver import StepFailure

    try:
        history, model, status = one_run(args, comm, log, material, iso, args.cells_under,
                                         out, mesh, length, depth)
    except CheckpointError as exc:
        log(f"error: cannot continue from {str(args.restart)!r}: {exc}")
        from petsc4py import PETSc

        PETSc.Options()["options_left"] = "0"  # the solver never ran: no "Option left" lines
        return 2
    except ValueError as exc:
        log(f"error: {exc}")
        return 2
    except RunInterrupted as exc:
        command = continue_command(sys.argv[1:], out, comm.size, sys.argv[0])
        log(f"interrupted: {exc}; checkpoint in {exc.checkpoint}\ncontinue with: {command}")
        return 3
    except StepFailure as exc:  # before the first step: nothing to write
        log(f"the run failed at the start: {exc}")
        return 1
    lim = footing.limit_load(history, up_to)
    summary = make_summary(args, model, history, lim, prandtl, angles, up_to, status,
                           time.perf_counter() - t0)
    plot_curve(history, summary, out) if comm.rank == 0 else None
    if comm.rank == 0:
        (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    kind = "a peak" if lim["peak"] else "no peak: the largest, at the end"
    log(f"limit load {summary['limit_load_kPa']:.1f} kPa = {summary['limit_over_q0']:.2f} q0 "
        f"at s/B = {100 * lim['s_over_B']:.2f} % ({kind}); "
        f"{summary['where']}; {time.perf_counter() - t0:.1f} s; results in {out}")
    if status:
        log("the run diverged before the final settlement (exit 1; outputs kept)")
    return status


def collective_collect(comm) -> None:
    """The cyclic garbage collection on every rank at the same point."""
    comm.barrier()
    gc.collect()
    comm.barrier()


def equivalent_angle(limit_over_q0: float) -> float:
    """The friction angle (deg) whose Prandtl N_q is ``limit_over_q0`` (NaN below 1)."""
    from h3d_fenicsx.fem.footing import prandtl_nq

    if not limit_over_q0 >= 1.0:
        return float("nan")
    a, b = 0.0, 89.0
    for _ in range(60):
        m = 0.5 * (a + b)
        a, b = (m, b) if prandtl_nq(m) < limit_over_q0 else (a, m)
    return 0.5 * (a + b)


def make_summary(args, model, history, lim, prandtl, angles, up_to, status, wall) -> dict:
    q0 = args.q0
    limit = lim["pressure"] / 1e3
    lo, hi = prandtl["large_strain"]["q_ult_kPa"], prandtl["peak"]["q_ult_kPa"]
    phi_eq = equivalent_angle(limit / q0)
    if limit < lo:
        where = (f"below both Prandtl values: {100 * limit / lo:.0f} % of the large-strain "
                 f"one, {100 * limit / hi:.0f} % of the peak one")
    elif limit <= hi:
        where = "between the large-strain and the peak Prandtl values"
    else:
        where = "above both Prandtl values"
    where += f" (the N_q of phi = {phi_eq:.1f} deg)"
    for value in prandtl.values():
        value["limit_over_q_ult"] = limit / value["q_ult_kPa"]
    return {
        "limit_load_kPa": limit, "limit_over_q0": limit / q0, "limit_s_over_B": lim["s_over_B"],
        "limit_is_peak": lim["peak"], "limit_up_to_s_over_B": up_to,
        "final_s_over_B": float(history["s_over_B"][-1]), "diverged": bool(status),
        "where": where, "phi_equivalent_deg": phi_eq if math.isfinite(phi_eq) else None,
        "prandtl": prandtl, "friction_angles": angles,
        "q0_kPa": q0, "B_m": args.B, "D_N": args.D, "cells_under": model.settings.cells_under,
        "h_mm": 1e3 * model.settings.h, "cells": int(model.n_cells),
        "unknowns": model.counts, "orientations": args.h3d_orientations,
        "ranks": model.comm.size, "initial_motion_over_B": model.initial_motion,
        "initial_pressure_kPa": float(history["pressure"][0] / 1e3), "wall_s": wall,
    }


def mesh_study(args, comm, log, material, iso, prandtl, angles, up_to, t0) -> int:
    """Three meshes (n/4, n/2, n cells under the half footing): the limit load of each."""
    from h3d_fenicsx.fem import footing

    rows, status = [], 0
    n = args.cells_under
    for cells in (n // 4, n // 2, n):
        out = args.output / f"n{cells}"
        if comm.rank == 0:
            out.mkdir(parents=True, exist_ok=True)
        comm.barrier()
        start = time.perf_counter()
        log(f"== mesh n = {cells}")
        history, model, st = one_run(args, comm, log, material, iso, cells, out)
        lim = footing.limit_load(history, up_to)
        summary = make_summary(args, model, history, lim, prandtl, angles, up_to, st,
                               time.perf_counter() - start)
        if comm.rank == 0:
            (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        rows.append({"cells_under": cells, "h_mm": summary["h_mm"],
                     "cells": summary["cells"], "limit_load_kPa": summary["limit_load_kPa"],
                     "limit_s_over_B": lim["s_over_B"], "limit_is_peak": int(lim["peak"]),
                     "final_s_over_B": summary["final_s_over_B"], "diverged": st,
                     "wall_s": summary["wall_s"], "ranks": comm.size})
        status = max(status, st)
        del model
        collective_collect(comm)
    change = abs(rows[-1]["limit_load_kPa"] - rows[-2]["limit_load_kPa"]) / rows[-1][
        "limit_load_kPa"]
    if comm.rank == 0:
        with (args.output / "mesh_study.csv").open("w") as f:
            f.write(",".join(rows[0]) + "\n")
            for r in rows:
                f.write(",".join(f"{v:.6g}" if isinstance(v, float) else str(v)
                                 for v in r.values()) + "\n")
    for r in rows:
        log(f"n = {r['cells_under']:3d}  h = {r['h_mm']:6.2f} mm  {r['cells']:6d} triangles  "
            f"limit load {r['limit_load_kPa']:8.1f} kPa at s/B {100 * r['limit_s_over_B']:.2f} %"
            f"  {r['wall_s']:7.1f} s")
    log(f"the two finest meshes differ by {100 * change:.1f} % "
        f"({'within' if change <= 0.03 else 'NOT within'} 3 %); "
        f"{time.perf_counter() - t0:.1f} s")
    return status


if __name__ == "__main__":
    sys.exit(main())
