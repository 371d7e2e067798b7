"""Calibrate the 3D-H parameters against laboratory tests: ``h3d-calibrate``.

The law's response depends on ``kn / r_g`` (a stress), ``kt / kn``, ``phi_g`` and the
initial void ratio (H3D-NOTES §4; Xiong, Nicot & Yin 2017, eqs. 1, 16-20). This module
fits any subset of the parameters to a set of laboratory tests by weighted least
squares, running the material-point drivers (:mod:`h3d_fenicsx.point.laboratory`) for every
test and parameter vector, in parallel.

What is compared (all in the laboratory convention, compression positive):

* **drained** triaxial: q and the volumetric strain eps_v against the axial strain;
* **undrained** triaxial: q and p against the axial strain;
* **isotropic** compression: eps_v (equivalently e) against p;
* **oedometric** compression (``--format kfs-oedometer``, or a csv column mapped to
  ``sigma_v``): the void ratio against the **vertical stress** sigma_v, the quantity an
  oedometer controls and measures, at the readings of every branch (loading, unloading,
  reloading) from 25 kPa on (below it the readings include the seating). The model run
  (:func:`~h3d_fenicsx.point.oedometer.oedometric_sigma_v`) starts with a K0 compression
  from its unloaded state to 25 kPa, from the model e0 whose void ratio there is the
  laboratory's at 25 kPa on first loading (the root find below), then follows the test's
  branches (unloading stops at 25 kPa, where the sand's stiffness is still finite) in
  steps of at most 0.05 in ln sigma_v; the e residuals are divided by the test's fall of e
  on first loading and weighted by the share of ln sigma_v each reading stands for. The
  report gives the fall of e from 25 to 400 kPa, model over laboratory, and the fraction
  of it recovered on unloading. The former p-based oedometric type is refused with a
  one-line message.

The model and the laboratory are put on the same footing as follows.

* **Void ratio.** The laboratory ``e0`` is the void ratio at the start of shearing,
  after consolidation. The model starts stress-free at its own ``e0`` (eq. 20 fixes
  alpha0) and is compressed isotropically to the test's ``p0``; its ``e0`` is found by a
  scalar root find (:func:`model_e0`: secant steps, bracketed by
  :func:`scipy.optimize.brentq` if they stall) so that the void ratio *after* that
  compression equals the laboratory one to 1e-10. A laboratory ``e0`` whose model preimage lies
  outside the domain of eq. (20), [0.40509, 1.08946], is an input error at the starting
  parameters; during the fit such a trial is run from the end of the domain and flagged.
* **Strain measure.** The kernel integrates increments applied to the current
  geometry: its strains are logarithmic, ``eps = sum(d eps)``, ``e = (1 + e0) exp(-eps_v)
  - 1``. Laboratory strains are engineering strains (``dH/H0``, ``dV/V0``; the kfs files
  compute e from eps_v in that way), so the model's strains are converted,
  ``eps_eng = 1 - exp(-eps_log)``, before the comparison (``--strain-measure log`` if the
  data are logarithmic). At 20 % axial strain the two measures differ by 2.3 % strain.
* **Readings.** Only readings on the monotonic loading envelope of the loading variable
  (eps_a, or p for compression tests) enter: a reading counts only when it exceeds every
  earlier one, so unload-reload loops, pauses and repeated readings drop out
  (:func:`h3d_fenicsx.point.labdata.monotonic_envelope`). Each reading inside
  ``--eps-range`` is weighted by the share of the strain range it stands for (trapezoid
  rule), so uneven spacing does not weight densely read parts more, and every test's
  weights sum to one. With ``--at-strains 1,2,5,10,15,20`` the triaxial tests enter
  instead by their envelope interpolated at those axial strains (percent; those inside
  the range and the readings), with equal weights: the points at which the report gives
  the errors.
* **Normalisation.** Per test, q (and p, undrained) residuals are divided by the
  test's peak q inside the range, eps_v residuals by ``max(max |eps_v|, ev_floor)``
  (``ev_floor`` = 2 % by default), so that loose and dense tests and all pressures count
  alike; ``--weights q=1,ev=1`` weights the two kinds. After the peak of a test that
  softens (q at the end of the range more than 5 % below its peak: a dense test) eps_v is
  weighted by ``--post-peak-ev-weight`` (0.25): the measured volume change of a
  localised specimen is not that of a homogeneous element.
* **Objective.** ``F = (1/N_tests) sum_tests sum_readings w_i r_i^2``, i.e. the mean
  over the tests of the weighted mean square of the normalised residuals (sqrt(F) is an
  RMS error, a fraction of the peak for q).

The optimiser is :func:`scipy.optimize.least_squares` (trust-region reflective, with
bounds) in unit-scaled variables ``u`` in [0, 1] (log10 for the stiffnesses), with a
central-difference Jacobian at steps of 1 % of the range, all of whose runs are made in
one parallel batch: the law's response changes in small jumps with the parameters
(buckling events moving between load steps), so the objective has a jitter that much
smaller steps would mistake for slopes. ``--global`` runs
:func:`scipy.optimize.differential_evolution` (fixed seed) first and starts the local
fit from its best point. The standard errors come from the Jacobian at the optimum and
include that jitter (:func:`standard_errors`).

Model runs use the axisymmetric fast path (``axisym:`` sets,
:class:`~h3d_fenicsx.point.driver.DriverOptions` ``axisymmetric=True``, loading along x1;
default ``axisym:48x48+sym``, axial increments of 2e-4 up to 2 % and 1e-3 beyond, chosen
by ``demos/calibrate_kfs.py --study``: q within about 3 % of the peak (RMS) of the
default set at 1e-4 increments, eps_v within 0.13 %) in worker processes with one Numba
thread each; every run is deterministic and the residuals are assembled in a fixed order,
so the result does not depend on ``--jobs``.
At the optimum the tests are run again with the package's default orientation set
(``default`` = ``turned:40x40x40+sym``, general path, along x1) and the difference is
reported.

Outputs (``--out``): ``fitted.toml`` (a full parameter file, loadable by ``--params``),
``report.md``, ``report.csv``, ``objective.csv`` (the history), one PNG per test.

The modules, one concern each (the public names are importable from this package):

* :mod:`~h3d_fenicsx.point.calibrate.settings`: :class:`FitSettings`, the numerical
  settings with their defaults, and :class:`CalibrationError`;
* :mod:`~h3d_fenicsx.point.calibrate.fit_parameters`: the fitted parameters, their
  bounds and scaling;
* :mod:`~h3d_fenicsx.point.calibrate.targets`: the readings prepared for the objective;
* :mod:`~h3d_fenicsx.point.calibrate.runs`: the model runs, in worker processes;
* :mod:`~h3d_fenicsx.point.calibrate.compare`: a model run against a test;
* :mod:`~h3d_fenicsx.point.calibrate.fit`: the least-squares fit;
* :mod:`~h3d_fenicsx.point.calibrate.report`: the output files;
* :mod:`~h3d_fenicsx.point.calibrate.cli`: the command line.
"""

from h3d_fenicsx.point.calibrate.cli import build_parser, load_tests, main, setup_from_args
from h3d_fenicsx.point.calibrate.compare import (
    REPORT_STRAINS,
    model_at,
    model_curve,
    residuals,
    test_errors,
)
from h3d_fenicsx.point.calibrate.fit import (
    Calibration,
    CalibrationResult,
    HistoryRow,
    residual_variance,
    standard_errors,
)
from h3d_fenicsx.point.calibrate.fit_parameters import (
    DEFAULT_BOUNDS,
    FITTABLE,
    LOG_SCALE,
    RENEWAL_ONLY,
    VOLUMETRIC_ONLY,
    FitParameter,
    apply_values,
    default_bounds,
    make_fit_parameters,
    parameter_value,
    parse_bounds,
    parse_fit,
)
from h3d_fenicsx.point.calibrate.report import (
    check_out_dir,
    overall_numbers,
    plot_test,
    write_fitted_toml,
    write_history,
    write_outputs,
    write_report_csv,
    write_report_md,
)
from h3d_fenicsx.point.calibrate.runs import ModelRunner, RunSpec, model_e0, run_spec, simulate
from h3d_fenicsx.point.calibrate.settings import (
    CHECK_ORIENTATIONS,
    FIT_D_EPS,
    FIT_D_EPS_START,
    FIT_EPS_START,
    FIT_ORIENTATIONS,
    N_ISO,
    CalibrationError,
    FitSettings,
)
from h3d_fenicsx.point.calibrate.targets import ObjectiveOptions, Target, prepare_target

__all__ = [
    # settings
    "CHECK_ORIENTATIONS", "FIT_D_EPS", "FIT_D_EPS_START", "FIT_EPS_START", "FIT_ORIENTATIONS",
    "N_ISO", "CalibrationError", "FitSettings",
    # fitted parameters
    "DEFAULT_BOUNDS", "FITTABLE", "LOG_SCALE", "RENEWAL_ONLY", "VOLUMETRIC_ONLY", "FitParameter",
    "apply_values", "default_bounds", "make_fit_parameters", "parameter_value", "parse_bounds",
    "parse_fit",
    # targets
    "ObjectiveOptions", "Target", "prepare_target",
    # model runs
    "ModelRunner", "RunSpec", "model_e0", "run_spec", "simulate",
    # comparison
    "REPORT_STRAINS", "model_at", "model_curve", "residuals", "test_errors",
    # the fit
    "Calibration", "CalibrationResult", "HistoryRow", "residual_variance", "standard_errors",
    # outputs
    "check_out_dir", "overall_numbers", "plot_test", "write_fitted_toml", "write_history",
    "write_outputs", "write_report_csv", "write_report_md",
    # command line
    "build_parser", "load_tests", "main", "setup_from_args",
]
