"""The fitted parameters: which can be fitted, their bounds, the optimiser's scaling.

The law's response depends on ``kn / r_g`` (a stress), ``kt / kn``, ``phi_g`` and the
initial void ratio (H3D-NOTES §4; Xiong, Nicot & Yin 2017, eqs. 1, 16-20): parameters
that set the same ratio cannot be fitted together, and ``e0`` is set per test from the
laboratory void ratio (eq. 20). The optimiser works on unit-scaled variables ``u`` in
[0, 1], log10 for the stiffnesses, lengths and the renewal strain (:class:`FitParameter`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence

import numpy as np

from h3d_fenicsx.law.parameters import H3DParameters
from h3d_fenicsx.point.calibrate.settings import CalibrationError

#: Parameters that can be fitted (TOML names, plus kn_over_r_g with r_g fixed).
FITTABLE = ("kn_over_r_g", "kn", "r_g", "kt_over_kn", "kt", "phi_g", "renewal_strain",
            "renewal_load", "rearrangement_strain", "critical_state_slope")
#: Fitted on a log10 scale (stiffnesses, lengths, the renewal and rearrangement strains:
#: positive, wide ranges).
LOG_SCALE = ("kn_over_r_g", "kn", "r_g", "kt", "renewal_strain", "rearrangement_strain")
#: Parameters that act only with a renewal (``renewal = "turnover"`` in the start set).
RENEWAL_ONLY = ("renewal_strain", "renewal_load")
#: Parameters that act only with the volumetric mechanism (``volumetric =
#: "rearrangement"`` in the start set).
VOLUMETRIC_ONLY = ("rearrangement_strain", "critical_state_slope")
#: Default bounds (inside the validated ranges of H3DParameters; kn, kt/kn are open-ended
#: there). kn/r_g: 1e7-1e10 Pa puts p0/(kn/r_g), which sets where the peak and the end of
#: the contraction are (demos/report/README.md §1), between 1e-5 and 4e-2 for 100-400 kPa.
DEFAULT_BOUNDS = {
    "kn_over_r_g": (1e7, 1e10),
    "kt_over_kn": (0.05, 1.5),
    "phi_g": (10.0, 50.0),
    "renewal_strain": (0.005, 0.2),
    "renewal_load": (0.0, 1.0),
    "rearrangement_strain": (0.5, 30.0),
    "critical_state_slope": (0.0, 0.05),
}
#: Pairs that cannot be fitted together (the response depends on kn/r_g and kt/kn only).
_CONFLICTS = (("kn", "kn_over_r_g"), ("r_g", "kn_over_r_g"), ("kn", "r_g"), ("kt", "kt_over_kn"))
_NOT_FITTABLE = {
    "e0": "it is set per test from the laboratory void ratio (root find)",
    "alpha0": "it is derived from e0 (eq. 20)",
    "substeps": "it is an integer option, not a material parameter",
    "orientations": "it is an option, not a material parameter",
    "localisation": "it is an option, not a material parameter",
    "buckling": "it is an option, not a material parameter",
    "renewal": "it is an option (set it in the --params file), not a material parameter",
}


def default_bounds(name: str, base: H3DParameters) -> tuple[float, float]:
    """Default bounds of a fittable parameter (documented in :data:`DEFAULT_BOUNDS`)."""
    if name in DEFAULT_BOUNDS:
        return DEFAULT_BOUNDS[name]
    lo, hi = DEFAULT_BOUNDS["kn_over_r_g"]
    if name == "kn":
        return lo * base.r_g, hi * base.r_g
    if name == "r_g":
        return base.kn / hi, base.kn / lo
    if name == "kt":
        a, b = DEFAULT_BOUNDS["kt_over_kn"]
        return a * base.kn, b * base.kn
    raise CalibrationError(f"no default bounds for {name!r}")


def parameter_value(params: H3DParameters, name: str) -> float:
    """Value of a fittable parameter in a parameter set."""
    return params.kn_over_r_g if name == "kn_over_r_g" else float(getattr(params, name))


def apply_values(base: H3DParameters, names: Sequence[str], values: Sequence[float],
                 **extra) -> H3DParameters:
    """``base`` with the fitted parameters set (``kn_over_r_g`` sets kn at fixed r_g)."""
    kw = dict(extra)
    for n, v in zip(names, values, strict=True):
        v = float(v)
        if n == "kn_over_r_g":
            kw["kn"] = v * base.r_g
        else:
            kw[n] = v
    return base.with_overrides(**kw)


@dataclasses.dataclass(frozen=True)
class FitParameter:
    """One fitted parameter with its bounds and the scaling of the optimiser's variable.

    The optimiser works on ``u`` in [0, 1]: ``u = (T(x) - T(lo)) / (T(hi) - T(lo))`` with
    ``T = log10`` for :data:`LOG_SCALE` parameters, the identity otherwise.
    """

    name: str
    lower: float
    upper: float
    start: float

    @property
    def log(self) -> bool:
        return self.name in LOG_SCALE

    def _t(self, x):
        return np.log10(x) if self.log else np.asarray(x, dtype=float)

    def to_unit(self, x: float) -> float:
        lo, hi = self._t(self.lower), self._t(self.upper)
        return float((self._t(x) - lo) / (hi - lo))

    def from_unit(self, u: float) -> float:
        lo, hi = self._t(self.lower), self._t(self.upper)
        t = lo + (hi - lo) * float(u)
        x = 10.0**t if self.log else t
        return float(min(max(x, self.lower), self.upper))

    def dx_du(self, x: float) -> float:
        """Derivative of the parameter with respect to the unit variable at ``x``."""
        lo, hi = self._t(self.lower), self._t(self.upper)
        return float((hi - lo) * (x * math.log(10.0) if self.log else 1.0))


def parse_fit(spec: str) -> list[str]:
    """``"kn_over_r_g,kt_over_kn,phi_g"`` -> the names, checked."""
    names = [s.strip() for s in str(spec).split(",") if s.strip()]
    if not names:
        raise CalibrationError("--fit is empty: name at least one parameter, e.g. "
                               "--fit kn_over_r_g,kt_over_kn,phi_g")
    for n in names:
        if n in _NOT_FITTABLE:
            raise CalibrationError(f"--fit {n}: {n} cannot be fitted: {_NOT_FITTABLE[n]}")
        if n not in FITTABLE:
            raise CalibrationError(f"--fit: unknown parameter {n!r}; fittable: "
                                   f"{', '.join(FITTABLE)}")
    if len(set(names)) != len(names):
        raise CalibrationError(f"--fit {spec!r}: a parameter is named twice")
    for a, b in _CONFLICTS:
        if a in names and b in names:
            raise CalibrationError(f"--fit: {a} and {b} cannot be fitted together (the response "
                                   "depends on kn/r_g and kt/kn only)")
    return names


def parse_bounds(items: Sequence[str] | None) -> dict[str, tuple[float, float]]:
    """``["phi_g=20:45", ...]`` -> ``{"phi_g": (20.0, 45.0)}`` (syntax only)."""
    out: dict[str, tuple[float, float]] = {}
    for item in items or []:
        for part in str(item).split(","):
            part = part.strip()
            if not part:
                continue
            try:
                name, rng = part.split("=", 1)
                lo_s, hi_s = rng.split(":", 1)
                lo, hi = float(lo_s), float(hi_s)
            except ValueError:
                raise CalibrationError(f"--bounds {part!r} is not understood: use NAME=LOW:HIGH, "
                                       "e.g. phi_g=20:45") from None
            name = name.strip()
            if not (math.isfinite(lo) and math.isfinite(hi)):
                raise CalibrationError(f"--bounds {part!r}: the bounds must be finite numbers")
            if not lo < hi:
                raise CalibrationError(f"--bounds {part!r}: the lower bound must be below the "
                                       "upper one")
            out[name] = (lo, hi)
    return out


def make_fit_parameters(names: Sequence[str], bounds: Mapping[str, tuple[float, float]],
                        base: H3DParameters) -> list[FitParameter]:
    """The fitted parameters with their bounds, checked against the validated ranges.

    Raises:
        CalibrationError: bounds for a parameter that is not fitted, a bound outside the
            validated range of :class:`H3DParameters`, a log-scaled bound <= 0, or a
            starting value outside the bounds.
    """
    inert = [n for n in names if n in RENEWAL_ONLY and base.renewal == "none"]
    if inert:
        raise CalibrationError(f"--fit {inert[0]}: it acts only with a renewal; set renewal = "
                               "\"turnover\" in the --params file")
    inert = [n for n in names if n in VOLUMETRIC_ONLY and base.volumetric == "none"]
    if inert:
        raise CalibrationError(f"--fit {inert[0]}: it acts only with the volumetric mechanism; "
                               "set volumetric = \"rearrangement\" in the --params file")
    extra = sorted(set(bounds) - set(names))
    if extra:
        raise CalibrationError(f"--bounds {extra[0]}=...: {extra[0]} is not fitted (--fit "
                               f"{','.join(names)})")
    out = []
    for n in names:
        lo, hi = bounds.get(n, default_bounds(n, base))
        for which, v in (("lower", lo), ("upper", hi)):
            if n in LOG_SCALE and v <= 0.0:
                raise CalibrationError(f"--bounds {n}={lo:g}:{hi:g}: the {which} bound {v:g} is "
                                       f"outside the validated range ({n} > 0)")
            try:
                apply_values(base, [n], [v])
            except ValueError as exc:
                raise CalibrationError(f"--bounds {n}={lo:g}:{hi:g}: the {which} bound is outside "
                                       f"the validated range: {exc}") from None
        start = parameter_value(base, n)
        if not lo <= start <= hi:
            raise CalibrationError(f"the starting value {n} = {start:g} (from --params) is outside "
                                   f"its bounds {lo:g}:{hi:g}; change --bounds or --params")
        out.append(FitParameter(n, float(lo), float(hi), float(start)))
    return out
