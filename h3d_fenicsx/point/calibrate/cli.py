"""The command line ``h3d-calibrate`` (also ``python -m h3d_fenicsx.point.calibrate``).

The options, the laboratory files and manifests named on it, every input checked before
the fit starts (:func:`setup_from_args`); bad input exits with status 2 and one line.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from collections.abc import Sequence

from h3d_fenicsx.law import parameters as h3d_parameters
from h3d_fenicsx.law.parameters import H3DParameters
from h3d_fenicsx.point import labdata
from h3d_fenicsx.point.calibrate.fit import Calibration
from h3d_fenicsx.point.calibrate.fit_parameters import (
    FITTABLE,
    make_fit_parameters,
    parse_bounds,
    parse_fit,
)
from h3d_fenicsx.point.calibrate.report import _pc, check_out_dir, overall_numbers, write_outputs
from h3d_fenicsx.point.calibrate.settings import (
    FIT_D_EPS,
    FIT_D_EPS_START,
    FIT_EPS_START,
    FIT_ORIENTATIONS,
    CalibrationError,
    FitSettings,
)
from h3d_fenicsx.point.calibrate.targets import ObjectiveOptions
from h3d_fenicsx.point.labdata import LabDataError, LabTest


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error message (exit status 2)."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message}\n")


def _range(spec: str) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in spec.split(":"))
    except ValueError:
        raise CalibrationError(f"--eps-range {spec!r} is not understood: use LOW:HIGH in "
                               "fractions, e.g. 0:0.20") from None
    return lo, hi


def _strains(spec: str | None) -> tuple[float, ...] | None:
    """``"1,2,5"`` (percent) -> (0.01, 0.02, 0.05)."""
    if spec is None:
        return None
    try:
        return tuple(float(x) / 100.0 for x in spec.split(",") if x.strip())
    except ValueError:
        raise CalibrationError(f"--at-strains {spec!r} is not understood: give percentages "
                               "separated by commas, e.g. 1,2,5,10,15,20") from None


def _weights(spec: str | None) -> dict[str, float]:
    out = {}
    for part in (spec or "").split(","):
        if not part.strip():
            continue
        try:
            k, v = part.split("=", 1)
            k = k.strip()
            if k not in ("q", "ev", "p"):
                raise ValueError
            out[k] = float(v)
        except ValueError:
            raise CalibrationError(f"--weights {part!r} is not understood: use q=W,ev=W,p=W") \
                from None
    return out


def build_parser() -> argparse.ArgumentParser:
    """The parser of ``h3d-calibrate`` / ``python -m h3d_fenicsx.point.calibrate``."""
    p = _Parser(
        prog="h3d-calibrate",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Fit 3D-H parameters to laboratory tests (weighted least squares of q and "
                    "eps_v against eps_a for drained, q and p for undrained triaxial tests, eps_v "
                    "against p for isotropic compression, the void ratio against the vertical "
                    "stress on each branch for oedometric tests).",
        epilog="Strains are fractions after unit conversion (--eps-range 0:0.20 = 0 to 20 %% "
               "axial strain); stresses in the file's unit (--units), --p0 in kPa. A .toml "
               "TEST_FILE is a manifest: [[test]] tables with file, type, format, columns, "
               "units, p0_kPa, e0, name. Bad input exits with status 2.")
    p.add_argument("tests", nargs="+", metavar="TEST_FILE",
                   help="laboratory test files (kfs or csv) or TOML manifests")
    p.add_argument("--fit", required=True,
                   help=f"comma-separated parameters to fit, of {', '.join(FITTABLE)}")
    p.add_argument("--params", metavar="START.toml", default=None,
                   help="starting and fixed parameters (default: the shipped set)")
    p.add_argument("--bounds", action="append", default=[], metavar="NAME=LOW:HIGH",
                   help="bounds of a fitted parameter (repeatable); defaults: kn_over_r_g "
                        "1e7:1e10 Pa, kt_over_kn 0.05:1.5, phi_g 10:50 deg, kn and kt from those")
    p.add_argument("--eps-range", default="0:0.20", metavar="LOW:HIGH",
                   help="axial-strain range of the readings used, as fractions of the converted "
                        "strain (0:0.20 = 0 to 20 %%; default 0:0.20)")
    p.add_argument("--format", choices=labdata.FORMATS, default=None,
                   help="file format (default: csv for .csv files, else kfs; kfs-oedometer: "
                        "the oedometric tests of the KFS database, sigma1 kPa, eps1 %%, void "
                        "ratio, of type oedometric)")
    p.add_argument("--columns", default=None, metavar="Q=COL,...",
                   help="csv: quantity=column (1-based number or header name) for eps_a, eps_v, "
                        "q, p, e, sigma_v (oedometric), e.g. eps_a=1,eps_v=2,q=6")
    p.add_argument("--units", default=None, metavar="STRAIN,STRESS",
                   help="units of the file: strain percent|permille|fraction, stress Pa|kPa|MPa "
                        "(default percent,kPa)")
    p.add_argument("--type", action="append", default=None, choices=labdata.TEST_TYPES,
                   help="test type: once for all files or once per file (default drained; "
                        "oedometric for --format kfs-oedometer). An oedometric test is run "
                        "and compared by the vertical stress: from 25 kPa (the model's e0 "
                        "gives the laboratory e there after a K0 start), e at the readings' "
                        "sigma_v on each branch (loading, unloading to 25 kPa, reloading); a "
                        "csv file maps its columns with --columns sigma_v=N,e=M (or eps_a)"),
    p.add_argument("--p0", action="append", type=float, default=None, metavar="KPA",
                   help="starting pressure in kPa for files without a p column (once, or once per "
                        "file)")
    p.add_argument("--e0", action="append", type=float, default=None,
                   help="void ratio at the start of the test for files without a void-ratio "
                        "column (once, or once per file)")
    p.add_argument("--strain-measure", choices=("engineering", "log"), default="engineering",
                   help="strain measure of the laboratory data (default engineering: dH/H0, "
                        "dV/V0); the model's logarithmic strains are converted to it")
    p.add_argument("--weights", default=None, metavar="q=1,ev=1,p=1",
                   help="weights of the q, eps_v and p residuals (default 1 each)")
    p.add_argument("--ev-floor", type=float, default=0.02,
                   help="smallest volumetric scale of the eps_v residuals (fraction, default 0.02)")
    p.add_argument("--post-peak-ev-weight", type=float, default=0.25,
                   help="factor on the eps_v weights after the peak of softening (dense) tests, "
                        "whose measured eps_v is affected by localisation (default 0.25)")
    p.add_argument("--at-strains", default=None, metavar="PCT,...",
                   help="compare triaxial tests only at these axial strains (percent, e.g. "
                        "1,2,5,10,15,20: the report's), equally weighted, instead of at every "
                        "reading")
    p.add_argument("--global", dest="global_stage", action="store_true",
                   help="differential evolution (fixed seed) before the local fit")
    p.add_argument("--jobs", type=int, default=len(os.sched_getaffinity(0)),
                   help="worker processes (default: the cores available, "
                        f"{len(os.sched_getaffinity(0))} here)")
    p.add_argument("--orientations", default=FIT_ORIENTATIONS,
                   help=f"orientation set of the fit (default {FIT_ORIENTATIONS}: the "
                        "axisymmetric fast path)")
    p.add_argument("--d-eps", type=float, default=FIT_D_EPS,
                   help=f"axial strain increment of the model runs beyond --eps-start "
                        f"(logarithmic; default {FIT_D_EPS:g})")
    p.add_argument("--d-eps-start", type=float, default=FIT_D_EPS_START,
                   help=f"axial strain increment up to --eps-start (default {FIT_D_EPS_START:g})")
    p.add_argument("--eps-start", type=float, default=FIT_EPS_START,
                   help=f"axial strain of the finer first part of the model runs (default "
                        f"{FIT_EPS_START:g}; 0: uniform --d-eps)")
    p.add_argument("--diff-step", type=float, default=0.01,
                   help="finite-difference step of the Jacobian in the unit-scaled variables "
                        "(default 0.01 of the bound range, log10 for stiffnesses)")
    p.add_argument("--jacobian", choices=("central", "forward"), default="central",
                   help="finite differences of the Jacobian (default central: 2 runs of every "
                        "test per parameter, accurate at the large steps the jitter needs)")
    p.add_argument("--max-evals", type=int, default=40,
                   help="largest number of objective evaluations of the local fit (default 40)")
    p.add_argument("--ftol", type=float, default=5e-3,
                   help="least_squares ftol: stop when an iteration lowers the objective by less "
                        "than this fraction (default 5e-3; the objective's jitter makes smaller "
                        "changes meaningless)")
    p.add_argument("--xtol", type=float, default=1e-3, help="least_squares xtol (default 1e-3)")
    p.add_argument("--de-popsize", type=int, default=5,
                   help="global stage: population per parameter (default 5)")
    p.add_argument("--de-maxiter", type=int, default=6,
                   help="global stage: generations after the first (default 6)")
    p.add_argument("--seed", type=int, default=12345, help="global stage seed (default 12345)")
    p.add_argument("--no-check", action="store_true",
                   help="skip the re-run at the optimum with the default orientation set")
    p.add_argument("--check-tests", type=int, default=None, metavar="N",
                   help="re-run only N tests (spread over the list) in the check (default all)")
    p.add_argument("--no-plots", action="store_true", help="do not write the PNG figures")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    return p


def _per_file(values, n: int, name: str):
    if values is None:
        return [None] * n
    if len(values) == 1:
        return list(values) * n
    if len(values) != n:
        raise CalibrationError(f"--{name} is given {len(values)} times for {n} test files: give it "
                               "once (for all) or once per file")
    return list(values)


def load_tests(args: argparse.Namespace) -> list[LabTest]:
    """The laboratory tests named on the command line (files and manifests)."""
    files = list(args.tests)
    types = _per_file(args.type, len(files), "type")
    p0s = _per_file(args.p0, len(files), "p0")
    e0s = _per_file(args.e0, len(files), "e0")
    tests: list[LabTest] = []
    for f, kind, p0, e0 in zip(files, types, p0s, e0s, strict=True):
        if f.lower().endswith(".toml"):
            defaults = {"format": args.format, "columns": args.columns, "units": args.units,
                        "type": kind, "p0_kPa": p0, "e0": e0}
            tests.extend(labdata.read_manifest(f, {k: v for k, v in defaults.items()
                                                   if v is not None}))
        else:
            tests.append(labdata.read_test(f, fmt=args.format, kind=kind,
                                           columns=args.columns, units=args.units,
                                           p0=None if p0 is None else 1e3 * p0, e0=e0))
    # equal names (files of the same stem in different folders): number them, for the figures
    total = {n: sum(t.name == n for t in tests) for n in {t.name for t in tests}}
    seen: dict[str, int] = {}
    for t in tests:
        if total[t.name] > 1:
            base = t.name
            seen[base] = seen.get(base, 0) + 1
            t.name = f"{base}-{seen[base]}"
    return tests


def setup_from_args(args: argparse.Namespace, log=print) -> Calibration:
    """Check every input and build the :class:`Calibration` (CalibrationError if bad)."""
    names = parse_fit(args.fit)
    bounds = parse_bounds(args.bounds)
    try:
        base = (H3DParameters.from_toml(args.params) if args.params
                else h3d_parameters.default_parameters())
    except (ValueError, OSError) as exc:
        raise CalibrationError(f"--params: {exc}") from None
    fit = make_fit_parameters(names, bounds, base)
    w = _weights(args.weights)
    options = ObjectiveOptions(eps_range=_range(args.eps_range), w_q=w.get("q", 1.0),
                               w_ev=w.get("ev", 1.0), w_p=w.get("p", 1.0),
                               ev_floor=args.ev_floor, post_peak_ev_weight=args.post_peak_ev_weight,
                               strain_measure=args.strain_measure,
                               at_strains=_strains(args.at_strains))
    settings = FitSettings(orientations=args.orientations, d_eps=args.d_eps,
                           d_eps_start=args.d_eps_start, eps_start=args.eps_start,
                           diff_step=args.diff_step, jacobian=args.jacobian, ftol=args.ftol,
                           xtol=args.xtol,
                           max_evals=args.max_evals, global_stage=args.global_stage,
                           de_popsize=args.de_popsize, de_maxiter=args.de_maxiter, seed=args.seed,
                           check=not args.no_check, check_tests=args.check_tests, jobs=args.jobs)
    for name in ("ftol", "xtol"):
        v = getattr(args, name)
        if not (math.isfinite(v) and v > 0.0):
            raise CalibrationError(f"--{name} {v!r} is not allowed: it must be > 0")
    check_out_dir(args.out)
    if not args.no_plots:
        try:
            import matplotlib  # noqa: F401
        except ImportError:
            raise CalibrationError("the figures need matplotlib, which does not import here: "
                                   "install it or pass --no-plots") from None
    tests = load_tests(args)
    return Calibration(tests, fit, base, options, settings, log=log)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``h3d-calibrate``; exit status 0, 2 on bad input, 1 on a failure."""
    parser = build_parser()
    args = parser.parse_args(argv)
    log = (lambda s: None) if args.quiet else (lambda s: print(s, flush=True))
    import importlib.util

    if importlib.util.find_spec("scipy") is None:
        print("h3d-calibrate: error: scipy is not installed; the fit needs scipy.optimize "
              "(pip install scipy)", file=sys.stderr)
        return 2
    try:
        cal = setup_from_args(args, log)
        log(f"h3d-calibrate: {len(cal.tests)} test(s), fitting {', '.join(p.name for p in cal.fit)}"
            f" with {cal.settings.orientations} at d_eps {cal.settings.d_eps:g}, "
            f"{cal.settings.jobs} job(s)")
        result = cal.run()
        command = "h3d-calibrate " + " ".join(sys.argv[1:] if argv is None else argv)
        paths = write_outputs(result, args.out, command, plots=not args.no_plots)
    except (CalibrationError, LabDataError) as exc:
        print(f"h3d-calibrate: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("h3d-calibrate: interrupted", file=sys.stderr)
        return 130
    ov = overall_numbers(result)
    log(f"objective {result.start_objective:.5f} -> {result.objective:.5f}; mean error of q "
        f"{_pc(ov.get('mean_err_q'), 1)} % of the peak, of eps_v {_pc(ov.get('mean_err_ev'), 2)} %")
    for p, v, se, s in zip(result.fit, result.values, result.std_errors, result.identifiable,
                           strict=True):
        log(f"  {p.name} = {v:.6g} +- {se:.3g} ({s})")
    for w in result.warnings:
        log(f"warning: {w}")
    log(f"wrote {len(paths)} files in {args.out} ({result.timings['total_s']:.0f} s)")
    return 0
