"""The calibration's numerical settings and its input error.

:class:`FitSettings` holds the numerical settings of a calibration (the model runs'
orientation set and increments, the optimiser's differences and tolerances, the global
stage, the check at the optimum, the worker processes) with the command-line defaults
below; :class:`CalibrationError` is bad input to any part of the calibration (the command
line exits with status 2).
"""

from __future__ import annotations

import dataclasses
import math

#: Orientation set of the fit (fast path, loading axisymmetric about x1); chosen by the
#: study in ``demos/report/calibration/README.md`` (section 2).
FIT_ORIENTATIONS = "axisym:48x48+sym"
#: Axial strain increments of the fit's model runs (logarithmic strain), same study:
#: FIT_D_EPS_START up to FIT_EPS_START (the stiff start and the peak of loose tests),
#: FIT_D_EPS beyond.
FIT_D_EPS = 1e-3
FIT_D_EPS_START = 2e-4
FIT_EPS_START = 0.02
#: Stress increments of the isotropic compression to p0.
N_ISO = 20
#: The check at the optimum: the package's default set, general path, along x1.
CHECK_ORIENTATIONS = "default"


class CalibrationError(ValueError):
    """Bad input to the calibration (the command line exits with status 2)."""


@dataclasses.dataclass
class FitSettings:
    """Numerical settings of a calibration (command-line defaults)."""

    orientations: str = FIT_ORIENTATIONS
    d_eps: float = FIT_D_EPS
    d_eps_start: float = FIT_D_EPS_START
    eps_start: float = FIT_EPS_START
    n_iso: int = N_ISO
    diff_step: float = 0.01
    jacobian: str = "central"
    ftol: float = 5e-3
    xtol: float = 1e-3
    max_evals: int = 40
    global_stage: bool = False
    de_popsize: int = 5
    de_maxiter: int = 6
    seed: int = 12345
    check: bool = True
    check_tests: int | None = None
    check_orientations: str = CHECK_ORIENTATIONS
    jobs: int = 1

    def __post_init__(self):
        from h3d_fenicsx.law.orientations import check_orientation_name

        try:
            check_orientation_name(self.orientations)
            check_orientation_name(self.check_orientations)
        except ValueError as exc:
            raise CalibrationError(f"--orientations: {exc}") from None
        for flag, v in (("--d-eps", self.d_eps), ("--d-eps-start", self.d_eps_start)):
            if not (math.isfinite(v) and 0.0 < v <= 0.01):
                raise CalibrationError(f"{flag} {v!r} is not allowed: it must be in (0, 0.01]")
        if not (math.isfinite(self.eps_start) and 0.0 <= self.eps_start < 0.5):
            raise CalibrationError(f"--eps-start {self.eps_start!r} is not allowed: it must be in "
                                   "[0, 0.5)")
        if self.eps_start > 0.0:
            n = self.eps_start / self.d_eps_start
            if abs(n - round(n)) > 1e-9 * max(n, 1.0):
                raise CalibrationError(f"--eps-start {self.eps_start:g} is not a whole number of "
                                       f"--d-eps-start {self.d_eps_start:g}")
        if self.jacobian not in ("central", "forward"):
            raise CalibrationError(f"--jacobian {self.jacobian!r}: use central or forward")
        if not (0.0 < self.diff_step < 0.5):
            raise CalibrationError(f"--diff-step {self.diff_step!r}: must be in (0, 0.5)")
        for name in ("max_evals", "de_popsize", "de_maxiter", "n_iso"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 1):
                raise CalibrationError(f"{name} = {v!r} is not allowed: it must be an integer >= 1")
        if self.check_tests is not None and not (isinstance(self.check_tests, int)
                                                 and self.check_tests >= 0):
            raise CalibrationError(f"--check-tests {self.check_tests!r}: must be an integer >= 0")
