"""The ``h3d-point`` command line: material-point tests from the shell.

``h3d-point TEST [options]`` (or ``python -m h3d_fenicsx.point TEST [options]``) runs one
of the laboratory tests of :mod:`h3d_fenicsx.point.laboratory`, a cyclic test or a staged
programme (:mod:`h3d_fenicsx.point.paths`) and writes PREFIX.csv (one row per step, full
precision) and PREFIX.png::

    h3d-point drained --material elastic --p0 200e3 --eps-max 0.01 --d-eps 1e-4 \
        --out results/drained
    h3d-point oedometric --sigma-v 25,400,25,400 --out results/oedometer

The oedometric test is controlled by the vertical stress
(:mod:`h3d_fenicsx.point.oedometer`).

Every option is checked before any step of the law (:func:`run_cli`): a bad value exits
with status 2 and one line naming it, a run that does not converge with status 1. The
helpers shared with the other command lines are in :mod:`h3d_fenicsx.cli`.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from h3d_fenicsx.cli import check_writable_folder, parameters_from_cli
from h3d_fenicsx.law import parameters as h3d_parameters
from h3d_fenicsx.law.material import Material
from h3d_fenicsx.point.driver import (
    COMPONENTS,
    ConvergenceError,
    DriverError,
    DriverOptions,
    PointResults,
    _check_axis,
    _check_count,
    _check_positive,
    _n_increments,
)
from h3d_fenicsx.point.laboratory import (
    PathSegment,
    drained_triaxial,
    isotropic_compression,
    make_h3d_material,
    mixed_path,
    undrained_triaxial,
)
from h3d_fenicsx.point.oedometer import (
    START_MODES,
    OedometerResults,
    oedometric_sigma_v,
    parse_sigma_v,
    plot_oedometer,
)

__all__ = ["TESTS", "build_parser", "main", "run_cli"]

TESTS = ("isotropic", "drained", "undrained", "oedometric", "mixed", "cyclic", "path")

#: The help text on the ``axisym:`` orientation sets (``--help`` epilog).
_AXISYM_HELP = (
    "Orientation sets 'axisym:NPHIxNPSI' (one theta value, the stress averaged over "
    "theta) are valid only for loading axisymmetric about x1; with them the command line "
    "switches the drivers' axisymmetric path on (DriverOptions(axisymmetric=True): one "
    "lateral unknown, shear strains held at zero; the shear stresses then vanish by "
    "symmetry, so --shear stress and --shear strain give the same answer). Refused with "
    "such a set: --axis other than x1, and a 'mixed' path that is not axisymmetric about "
    "x1 (a shear component other than e:0, yy and zz not the same strain increment) or "
    "that controls the lateral stresses (yy=zz=s:..., which the axisymmetric path of "
    "'mixed' does not provide: use 'drained' or a full set such as turned:16x16x16+sym). "
    "Every value is checked before the run: a bad one (also a NaN) exits with status 2 "
    "and a message naming it; a run that does not converge exits with status 1.")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``h3d-point`` (``python -m h3d_fenicsx.point``)."""
    p = argparse.ArgumentParser(
        prog="h3d-point",
        description="Material-point tests (compression positive, stresses in Pa). Every "
                    "test starts with an isotropic compression to --p0 ('mixed': unless "
                    "--no-preload; 'oedometric': its own start, see --sigma-v, in kPa); "
                    "writes PREFIX.csv (one row per step, full precision) and PREFIX.png.",
        epilog=_AXISYM_HELP)
    p.add_argument("test", choices=TESTS,
                   help="the test to run ('cyclic': triaxial cycles, see the cyclic options; "
                        "'path': a staged programme from FILE)")
    p.add_argument("file", nargs="?", default=None,
                   help="path: the programme, a TOML file of [[stage]] tables (type = "
                        "isotropic | drained | undrained; p, q in Pa or eps_a; d_eps; see "
                        "h3d_fenicsx.point.paths); its isotropic stage replaces --p0")
    p.add_argument("--material", choices=("h3d", "elastic"), default="h3d",
                   help="constitutive law (default: h3d with the calibrated defaults)")
    p.add_argument("--young", type=float, default=100e6, help="elastic: E in Pa")
    p.add_argument("--poisson", type=float, default=0.25, help="elastic: Poisson ratio")
    p.add_argument("--p0", type=float, default=None,
                   help="confining / isotropic pressure in Pa (default 200e3; not oedometric)")
    p.add_argument("--n-iso", type=int, default=20,
                   help="stress increments to reach p0 (oedometric: of the start)")
    p.add_argument("--axis", default="x1",
                   help="loading axis: x1, x2 or x3 (axisym: orientation sets: x1 only)")
    p.add_argument("--eps-max", type=float, default=None,
                   help="final axial strain (default 0.25; not oedometric)")
    p.add_argument("--d-eps", type=float, default=None,
                   help="axial strain increment (default 1e-4; not oedometric)")
    p.add_argument("--set", action="append", default=[], metavar="COMP=e:VAL|s:VAL",
                   help="mixed: per component (xx yy zz yz xz xy; tensor components, "
                        "compression positive) a strain increment per step (e) or a stress "
                        "target in Pa reached at the last step (s); unset components: e:0")
    p.add_argument("--steps", type=int, default=100, help="mixed: number of steps")
    p.add_argument("--no-preload", action="store_true",
                   help="mixed: start from the unloaded state instead of p0")
    p.add_argument("--tol", type=float, default=1e-8, help="relative stress tolerance")
    p.add_argument("--max-iter", type=int, default=25, help="Newton iterations per attempt")
    p.add_argument("--shear", choices=("stress", "strain"), default="stress",
                   help="hold shear stresses (default) or shear strains at zero (the same "
                        "with an axisym: orientation set, see below)")
    p.add_argument("--progress", type=int, default=None, metavar="N",
                   help="print a progress line every N steps")
    p.add_argument("--out", default=None,
                   help="output prefix: writes PREFIX.csv and PREFIX.png (default h3d-<test>); "
                        "its folder is created and must be writable")
    p.add_argument("--no-png", action="store_true", help="do not write the PNG")
    c = p.add_argument_group(
        "cyclic", "triaxial cycles after the isotropic compression to --p0, between two "
                  "deviator stresses (--q-max, --q-min) or two axial strains (--eps-max, "
                  "--eps-min; from the start of the cycles), each branch in increments "
                  "--d-eps and ending exactly on its limit")
    c.add_argument("--cycles", type=int, default=10, help="number of cycles")
    c.add_argument("--undrained", action="store_true",
                   help="undrained (constant volume) cycles; default drained")
    c.add_argument("--q-max", type=float, default=None, help="upper deviator stress (Pa)")
    c.add_argument("--q-min", type=float, default=None, help="lower deviator stress (Pa)")
    c.add_argument("--eps-min", type=float, default=None,
                   help="lower axial strain; with it, --eps-max is the upper one")
    o = p.add_argument_group(
        "oedometric", "lateral strains zero, controlled by the vertical stress sigma_v: a "
                      "start to the first value of --sigma-v, then a branch to each further "
                      "value (loading, unloading, reloading), in steps of at most "
                      "--d-ln-sigma in ln sigma_v, each branch ending exactly on its value. "
                      "The CSV has sigma_v_kPa, eps_a_pct (= eps_v), e, sigma_h_kPa, K0 and "
                      "the driver's columns; --p0, --eps-max and --d-eps do not apply")
    o.add_argument("--sigma-v", default=None, metavar="KPA,KPA,...",
                   help="vertical stresses in kPa, the start then the branch ends, e.g. "
                        "25,400,25,400 (start at 25, load to 400, unload to 25, reload)")
    o.add_argument("--start", choices=START_MODES, default="oedometric",
                   help="how the start is reached from the unloaded state: oedometric (K0, "
                        "default) or isotropic")
    o.add_argument("--d-ln-sigma", type=float, default=0.05,
                   help="largest step in ln sigma_v on the branches (default 0.05)")
    h3d_parameters.add_arguments(p)
    return p


def _parse_sets(items: list[str]) -> tuple[list[str], list[float]]:
    """The ``--set`` options as per-component controls and values (finite, checked)."""
    control, values = ["e"] * 6, [0.0] * 6
    for item in items:
        try:
            comp, spec = item.split("=", 1)
            kind, val = spec.split(":", 1)
            i = COMPONENTS.index(comp.strip())
            if kind not in ("e", "s"):
                raise ValueError
            control[i], values[i] = kind, float(val)
        except ValueError:
            raise DriverError(
                f"--set {item!r} is not understood: use COMP=e:VALUE or COMP=s:VALUE with "
                f"COMP one of {', '.join(COMPONENTS)}") from None
        if not math.isfinite(values[i]):
            raise DriverError(f"--set {item!r} is not allowed: the value must be finite")
    return control, values


@dataclass
class _CliPlan:
    """A checked command line: everything the run needs, built before any work."""

    material: Material
    options: DriverOptions
    csv_path: Path
    png_path: Path | None
    segment: PathSegment | None = None
    stages: list | None = None
    sigma_v: tuple[float, ...] | None = None


def _check_axisymmetric(args: argparse.Namespace, name: str, control, values) -> None:
    """Refuse what an ``axisym:`` orientation set ``name`` cannot do (see ``_AXISYM_HELP``)."""
    why = (f"is not allowed with orientations = {name!r}: an axisym: set is valid only for "
           "loading axisymmetric about x1")
    if args.axis != "x1":
        raise DriverError(f"axis = {args.axis!r} {why}; use --axis x1 or a full set "
                          "(e.g. turned:16x16x16+sym)")
    if args.test != "mixed":
        return
    for i in (3, 4, 5):
        if control[i] != "e" or values[i] != 0.0:
            raise DriverError(
                f"--set {COMPONENTS[i]}={control[i]}:{values[i]!r} {why}: the shear components "
                "must stay e:0")
    lateral = f"--set yy={control[1]}:{values[1]!r} with zz={control[2]}:{values[2]!r}"
    if control[1] != control[2] or values[1] != values[2]:
        raise DriverError(f"{lateral} {why}: yy and zz must be the same")
    if control[1] == "s":
        raise DriverError(
            f"{lateral} is not allowed with orientations = {name!r}: the axisymmetric path "
            "of 'mixed' prescribes the lateral strains; for a lateral stress use the "
            "'drained' test or a full set (e.g. turned:16x16x16+sym)")


def _check_cli(args: argparse.Namespace) -> _CliPlan:
    """Check every option and build the material; raise naming the first bad value.

    Cheap: no step of the law is run and no output written (the output folder is
    created and a probe file written and removed in it); the 3D-H material, whose
    orientation set may take seconds to build, comes last.
    """
    import dataclasses

    from h3d_fenicsx.law.elastic import LinearElastic
    from h3d_fenicsx.law.orientations import ALIASES

    sigma_v = _check_oedometric(args)
    _check_positive("p0", args.p0, " Pa")
    _check_count("n_iso", args.n_iso)
    eps_max = _check_positive("eps_max", args.eps_max)
    d_eps = _check_positive("d_eps", args.d_eps)
    if args.test in ("drained", "undrained"):
        _n_increments(eps_max, d_eps)  # a whole number of increments
    _check_count("steps", args.steps)
    _check_count("max_iter", args.max_iter)
    if args.progress is not None:
        _check_count("progress", args.progress)
    _check_axis(args.axis)
    control, values = _parse_sets(args.set)
    # Both laws' options are checked whichever is used: a bad value is never ignored.
    elastic = LinearElastic(args.young, args.poisson)
    params = parameters_from_cli(args)
    h3d = args.material == "h3d"
    name = params.orientations
    axisymmetric = h3d and ALIASES.get(name, name).startswith("axisym:")
    if axisymmetric:
        _check_axisymmetric(args, name, control, values)
    opt = DriverOptions(tol=args.tol, max_iter=args.max_iter, shear=args.shear,
                        progress_every=args.progress,  # sub-steps: --substeps (parameters)
                        axisymmetric=axisymmetric)
    segment = (PathSegment("".join(control), values, args.steps) if args.test == "mixed"
               else None)
    stages = _programme_stages(args) if args.test in ("cyclic", "path") else None
    out = args.out if args.out else f"h3d-{args.test}"
    prefix = Path(out)
    if prefix.name in ("", ".", ".."):
        raise DriverError(f"out = {out!r} is not allowed: it must end in a file name prefix")
    csv_path = prefix.with_name(prefix.name + ".csv")
    png_path = None if args.no_png else prefix.with_name(prefix.name + ".png")
    if png_path is not None:
        import importlib.util

        if importlib.util.find_spec("matplotlib") is None:
            raise DriverError("the PNG needs matplotlib, which is not installed: install it "
                              "(pip install matplotlib) or pass --no-png")
    check_writable_folder(prefix.parent, f"out = {out!r}")
    for path in (csv_path, png_path):
        if path is not None and path.is_dir():
            raise DriverError(f"out = {out!r} is not allowed: {str(path)!r} is a folder")
    material = make_h3d_material(params) if h3d else elastic
    if h3d and material.orientations.axisymmetric != axisymmetric:  # the set says
        if material.orientations.axisymmetric:
            _check_axisymmetric(args, name, control, values)
        opt = dataclasses.replace(opt, axisymmetric=material.orientations.axisymmetric)
    return _CliPlan(material, opt, csv_path, png_path, segment, stages, sigma_v)


#: The defaults of the options an oedometric test does not take.
_NOT_OEDOMETRIC = {"p0": 200e3, "eps_max": 0.25, "d_eps": 1e-4}


def _check_oedometric(args: argparse.Namespace) -> tuple[float, ...] | None:
    """The oedometric options (the sigma_v list in Pa, else None); fills in the defaults
    of --p0, --eps-max and --d-eps, which an oedometric test refuses."""
    given = [k for k in _NOT_OEDOMETRIC if getattr(args, k) is not None]
    for k, v in _NOT_OEDOMETRIC.items():
        if getattr(args, k) is None:
            setattr(args, k, v)
    if args.test != "oedometric":
        if args.sigma_v is not None:
            raise DriverError(f"--sigma-v is not allowed with '{args.test}': it is an option "
                              "of 'oedometric'")
        return None
    if args.sigma_v is None or given:
        what = (f"--{given[0].replace('_', '-')} does not apply" if given
                else "--sigma-v is missing")
        raise DriverError(
            f"oedometric: {what}: the test is now controlled by the vertical stress, give "
            "--sigma-v KPA,... (e.g. 25,400,25,400: start, load, unload, reload); the former "
            "strain-controlled path after --p0 is 'mixed --set xx=e:D_EPS --steps N'")
    values = parse_sigma_v(args.sigma_v)
    if not (math.isfinite(args.d_ln_sigma) and 0.0 < args.d_ln_sigma <= 1.0):
        raise DriverError(f"d_ln_sigma = {args.d_ln_sigma!r} is not allowed: it must be in "
                          "(0, 1]")
    for s0, s1 in zip(values, values[1:], strict=False):
        if s0 == s1:
            raise DriverError(f"--sigma-v {args.sigma_v!r}: {s1 / 1e3:g} kPa repeats the "
                              "previous value, each branch must change sigma_v")
    return values


def _programme_stages(args: argparse.Namespace) -> list:
    """The stages of ``cyclic`` (from the options) or ``path`` (from the file), checked."""
    from h3d_fenicsx.point import paths

    if args.test == "path":
        if args.file is None:
            raise DriverError("path: give the programme file, e.g. 'path programme.toml'")
        stages, axis = paths.load_programme(args.file)
        if axis != args.axis and args.axis != "x1":
            raise DriverError(f"axis = {args.axis!r} differs from the programme's {axis!r}")
        args.axis = axis
        return stages
    if args.file is not None:
        raise DriverError(f"file = {args.file!r} is not allowed with 'cyclic' (only 'path')")
    for name in ("q_max", "q_min", "eps_min"):
        v = getattr(args, name)
        if v is not None and not math.isfinite(v):
            raise DriverError(f"{name} = {v!r} is not allowed: it must be finite")
    by_strain = args.eps_min is not None
    stages = paths.cyclic_stages(
        _check_count("cycles", args.cycles), drained=not args.undrained,
        q_max=args.q_max, q_min=args.q_min,
        eps_max=args.eps_max if by_strain else None, eps_min=args.eps_min,
        d_eps=args.d_eps)
    return [paths.Stage("isotropic", p=args.p0, n_steps=args.n_iso), *stages]


def run_cli(args: argparse.Namespace,
            log: Callable[[str], None] = print) -> PointResults | OedometerResults:
    """Run the test described by parsed ``args``; write CSV/PNG; return the results
    (:class:`~h3d_fenicsx.point.oedometer.OedometerResults` for ``oedometric``).

    Every option is checked first (:func:`_check_cli`), before any step of the law.

    Raises:
        DriverError, ValueError: A bad option (the message names it).
        ConvergenceError: The run did not converge.
    """
    plan = _check_cli(args)
    material, opt = plan.material, plan.options
    if plan.stages is not None:
        return _run_programme_cli(args, plan, log)
    if plan.sigma_v is not None:
        return _run_oedometric_cli(args, plan, log)
    if args.test == "mixed":
        state, strain = None, None
        if not args.no_preload:
            iso = isotropic_compression(material, args.p0, args.n_iso, options=opt,
                                        axis=args.axis)
            state, strain = iso.state, iso.end_strain
        res = mixed_path(material, state, [plan.segment], args.axis, opt, strain)
    else:
        iso = isotropic_compression(material, args.p0, args.n_iso, options=opt, axis=args.axis)
        strain = iso.end_strain
        if args.test == "isotropic":
            res = iso
        elif args.test == "drained":
            res = drained_triaxial(material, iso.state, args.eps_max, args.d_eps, args.axis,
                                   args.p0, opt, strain)
        else:
            res = undrained_triaxial(material, iso.state, args.eps_max, args.d_eps, args.axis,
                                     opt, strain)
        if res is not iso:
            res.preload = iso
    csv_path = res.to_csv(plan.csv_path)
    log(f"wrote {csv_path}")
    if plan.png_path is not None:
        png = res.plot(plan.png_path, title=f"{args.test} ({args.material}, axis {args.axis})")
        log(f"wrote {png}")
    return res


def _run_oedometric_cli(args: argparse.Namespace, plan: _CliPlan, log) -> OedometerResults:
    """``oedometric``: the sigma_v-controlled test; the CSV and the e-ln sigma_v PNG."""
    sv = plan.sigma_v
    res = oedometric_sigma_v(plan.material, sv[1:], sigma_start=sv[0], start=args.start,
                             d_ln_sigma=args.d_ln_sigma, n_start=args.n_iso, axis=args.axis,
                             options=plan.options)
    log(f"wrote {res.to_csv(plan.csv_path)}")
    if plan.png_path is not None:
        title = f"oedometric ({args.material}, axis {args.axis}, {args.start} start)"
        log(f"wrote {plot_oedometer([res], plan.png_path, title=title)}")
    return res


def _run_programme_cli(args: argparse.Namespace, plan: _CliPlan, log) -> PointResults:
    """``cyclic`` and ``path``: run the stages, write the CSV (with a ``stage`` column) and
    the PNG (cyclic: q-eps_a loops, q-p, p or eps_v per cycle; path: the six panels)."""
    import dataclasses

    from h3d_fenicsx.plotting import plot_cycles
    from h3d_fenicsx.point import paths

    opt = dataclasses.replace(plan.options, stop_on_failure=True)  # keep what was done
    res = paths.run_programme(plan.material, plan.stages, args.axis, opt, test=args.test)
    csv_path = res.to_csv(plan.csv_path)
    log(f"wrote {csv_path}")
    if plan.png_path is not None:
        title = f"{args.test} ({args.material}, axis {args.axis})"
        if args.test == "cyclic":
            cycle = np.where(res.stage >= 2, res.stage // 2, 0)
            png = plot_cycles(plan.png_path, res.eps_a, res.q, res.p, res.eps_v, cycle,
                              drained=not args.undrained, title=title)
        else:
            png = res.plot(plan.png_path, title=title)
        log(f"wrote {png}")
    if "failed" in res.meta:
        raise ConvergenceError(f"{res.meta['failed']} (the steps before it are in "
                               f"{str(csv_path)!r})")
    return res


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``h3d-point`` / ``python -m h3d_fenicsx.point``.

    Returns:
        0 on success, 2 for a bad option (argparse's own errors included; the last
        line of stderr names the value), 1 for a run that did not converge.
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        run_cli(args)
    except ConvergenceError as exc:
        print(f"h3d-point: error: {exc}", file=sys.stderr)
        return 1
    except (DriverError, ValueError) as exc:
        print(f"h3d-point: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
