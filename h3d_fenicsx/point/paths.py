"""Staged and cyclic laboratory programmes at the material point.

A programme is a list of :class:`Stage`, run one after the other on one material
point and recorded as one :class:`~h3d_fenicsx.point.driver.PointResults` (with a
``stage`` column): e.g. isotropic compression to 100 kPa, drained shear to
q = 150 kPa, undrained unloading to q = 0, ... A triaxial stage is strain
controlled, in increments ``d_eps`` of the axial strain (compression or extension,
whichever moves towards the target), and ends exactly on its target: the last
increment that would cross a deviator target is taken back and replaced by a
stress-controlled step onto it (a target beyond the peak, which the strain path
never crosses, ends the stage with an error naming it). Cyclic tests
(:func:`cyclic_stages`) are such programmes.

From a file (``h3d-point path FILE.toml``)::

    axis = "x1"                  # optional
    [[stage]]
    type = "isotropic"           # isotropic | drained | undrained
    p = 100e3                    # Pa
    [[stage]]
    type = "drained"
    q = 150e3                    # target deviator (Pa), or eps_a = 0.02 (from the start)
    d_eps = 1e-4
    [[stage]]
    type = "undrained"
    q = 0.0

Signs as in the laboratory: compression positive, stresses in Pa, strains as
fractions, the axial strain counted from the end of the first isotropic stage.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from h3d_fenicsx.law.material import Material
from h3d_fenicsx.point.controls import (
    _lateral,
    _shear_control,
    deviator_control,
    drained_control,
    undrained_control,
)
from h3d_fenicsx.point.driver import (
    AXES,
    ConvergenceError,
    DriverError,
    DriverOptions,
    PointDriver,
    PointResults,
    StepControl,
    _Recorder,
)

STAGE_TYPES = ("isotropic", "drained", "undrained")


@dataclass
class Stage:
    """One stage of a programme (laboratory convention: compression positive, Pa).

    Attributes:
        type: ``"isotropic"`` (stress controlled to the mean stress ``p``), ``"drained"``
            (lateral stress held at its value at the start of the stage) or
            ``"undrained"`` (constant volume).
        p: Isotropic stage: the mean stress reached (Pa), > 0.
        q: Triaxial stage: the deviator ``sigma_a - sigma_r`` at which it ends (Pa).
        eps_a: Triaxial stage: the axial strain (from the end of the first isotropic
            stage) at which it ends; give ``q`` or ``eps_a``.
        d_eps: Axial strain increment of a triaxial stage, > 0.
        n_steps: Stress increments of an isotropic stage.
        max_steps: A triaxial stage that has not reached its target after this many
            increments stops with an error.
    """

    type: str
    p: float | None = None
    q: float | None = None
    eps_a: float | None = None
    d_eps: float = 1e-4
    n_steps: int = 20
    max_steps: int = 100_000

    def __post_init__(self):
        if self.type not in STAGE_TYPES:
            raise DriverError(f"stage type = {self.type!r} is not allowed: use one of "
                              f"{', '.join(STAGE_TYPES)}")
        for name in ("p", "q", "eps_a"):
            v = getattr(self, name)
            if v is not None and not math.isfinite(float(v)):
                raise DriverError(f"stage {name} = {v!r} is not allowed: it must be finite")
        if self.type == "isotropic":
            if self.p is None or not self.p > 0:
                raise DriverError(f"isotropic stage: p = {self.p!r} Pa is not allowed: it "
                                  "must be given, finite and > 0")
        elif (self.q is None) == (self.eps_a is None):
            raise DriverError(f"{self.type} stage: give exactly one target, q (Pa) or eps_a")
        if not (math.isfinite(self.d_eps) and self.d_eps > 0):
            raise DriverError(f"stage d_eps = {self.d_eps!r} is not allowed: it must be > 0")
        for name in ("n_steps", "max_steps"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 1):
                raise DriverError(f"stage {name} = {v!r} is not allowed: an integer >= 1")


def cyclic_stages(cycles: int, drained: bool = True, q_max: float | None = None,
                  q_min: float | None = None, eps_max: float | None = None,
                  eps_min: float | None = None, d_eps: float = 1e-4) -> list[Stage]:
    """The stages of a cyclic triaxial test: ``cycles`` times to the upper limit and back.

    Limits as deviator stress (``q_max``, ``q_min``, Pa) or axial strain (``eps_max``,
    ``eps_min``, from the start of shearing). Put an isotropic stage in front.
    """
    if not (isinstance(cycles, int) and cycles >= 1):
        raise DriverError(f"cycles = {cycles!r} is not allowed: an integer >= 1")
    by_q = q_max is not None or q_min is not None
    by_eps = eps_max is not None or eps_min is not None
    if by_q == by_eps:
        raise DriverError("give the cycle limits as deviator stress (q_max and q_min) or as "
                          "axial strain (eps_max and eps_min), one pair")
    hi, lo, name = (q_max, q_min, "q") if by_q else (eps_max, eps_min, "eps")
    if hi is None or lo is None or not (math.isfinite(hi) and math.isfinite(lo)) or hi <= lo:
        raise DriverError(f"{name}_max = {hi!r} and {name}_min = {lo!r} are not allowed: both "
                          f"finite, with {name}_max > {name}_min")
    kind = "drained" if drained else "undrained"
    key = "q" if by_q else "eps_a"
    stages = []
    for _ in range(cycles):
        stages.append(Stage(kind, **{key: hi}, d_eps=d_eps))
        stages.append(Stage(kind, **{key: lo}, d_eps=d_eps))
    return stages


def load_programme(path) -> tuple[list[Stage], str]:
    """Stages (and the axis) of a TOML programme file (module docstring)."""
    path = Path(path)
    try:
        with path.open("rb") as f:
            data = tomllib.load(f)
    except FileNotFoundError:
        raise DriverError(f"programme file {str(path)!r} does not exist") from None
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise DriverError(f"programme file {str(path)!r} is not readable TOML: {exc}") from None
    unknown = sorted(set(data) - {"axis", "stage"})
    if unknown:
        raise DriverError(f"programme file {str(path)!r}: unknown key(s) {', '.join(unknown)}; "
                          "allowed: axis, [[stage]]")
    raw = data.get("stage")
    if not isinstance(raw, list) or not raw:
        raise DriverError(f"programme file {str(path)!r} has no [[stage]] tables")
    fields = set(Stage.__dataclass_fields__)
    stages = []
    for i, table in enumerate(raw, 1):
        bad = sorted(set(table) - fields)
        if bad:
            raise DriverError(f"programme file {str(path)!r}, stage {i}: unknown key(s) "
                              f"{', '.join(bad)}; allowed: {', '.join(sorted(fields))}")
        try:
            stages.append(Stage(**table))
        except DriverError as exc:
            raise DriverError(f"programme file {str(path)!r}, stage {i}: {exc}") from None
        except TypeError as exc:
            raise DriverError(f"programme file {str(path)!r}, stage {i}: {exc}") from None
    axis = data.get("axis", "x1")
    if axis not in AXES:
        raise DriverError(f"programme file {str(path)!r}: axis = {axis!r} is not allowed: use "
                          f"one of {', '.join(AXES)}")
    return stages, axis


def run_programme(material: Material, stages: Sequence[Stage], axis: str = "x1",
                  options: DriverOptions | None = None, state=None, strain=None,
                  test: str = "programme") -> PointResults:
    """Run the stages one after the other on one material point.

    Args:
        material: Any :class:`~h3d_fenicsx.law.material.Material`.
        stages: The programme.
        axis: The loading axis.
        options: Driver options (``stop_on_failure`` ends the programme early, with
            the reason in ``meta["failed"]``).
        state, strain: Starting state and its total strain (default: unloaded).
        test: Name of the test in the record.

    Returns:
        The record; ``stage`` gives the stage of every row (0 for the starting row),
        ``meta["stage_ends"]`` the last row of each stage.
    """
    if axis not in AXES:
        raise DriverError(f"axis = {axis!r} is not allowed: use one of {', '.join(AXES)}")
    if not stages:
        raise DriverError("the programme has no stages")
    opt = options or DriverOptions()
    drv = PointDriver(material, state, opt, strain)
    a = AXES[axis]
    rec = _Recorder(drv, test, axis, {"stages": [vars(s) for s in stages],
                                      **material.describe()})
    stage_of_row = [0]
    ends = []
    origin = None  # axial strain (soil) at the end of the first isotropic stage
    for k, stage in enumerate(stages, 1):
        try:
            if stage.type == "isotropic":
                _isotropic(drv, rec, stage, a, opt)
            else:
                if origin is None:
                    origin = -drv.strain[a]
                _triaxial(drv, rec, stage, a, opt, origin, k)
        except DriverError as exc:
            stage_of_row += [k] * (len(rec.rows) - len(stage_of_row))
            if not opt.stop_on_failure:  # a run that fails stays a ConvergenceError
                kind = ConvergenceError if isinstance(exc, ConvergenceError) else DriverError
                raise kind(f"stage {k} ({stage.type}): {exc}") from None
            rec.meta["failed"] = f"stage {k} ({stage.type}): {exc}"
            break
        stage_of_row += [k] * (len(rec.rows) - len(stage_of_row))
        ends.append(len(rec.rows) - 1)
    res = rec.results()
    if origin is not None:  # eps_a from the start of shearing
        res.eps_a = res.strain[:, a] - origin
    res.stage = np.array(stage_of_row, dtype=np.int64)
    res.meta["stage_ends"] = ends
    return res


def _soil_q_p(drv: PointDriver, a: int) -> tuple[float, float, float]:
    """q, p and the mean lateral stress of the committed state (compression positive)."""
    s = -drv.stress
    r1, r2 = _lateral(a)
    sig_r = 0.5 * (s[r1] + s[r2])
    return s[a] - sig_r, (s[a] + 2.0 * sig_r) / 3.0, sig_r


def _isotropic(drv: PointDriver, rec: _Recorder, stage: Stage, a: int, opt: DriverOptions):
    """Stress control of all normal components to p (the shear stresses held at zero)."""
    start = -drv.stress.copy()
    eye = np.eye(6)
    cols, rows = _shear_control(opt)
    r1, r2 = _lateral(a)
    goal = np.array([stage.p] * 3 + [0.0] * 3)
    for i in range(1, stage.n_steps + 1):
        s = start + (i / stage.n_steps) * (goal - start)
        if opt.axisymmetric:
            ctrl = StepControl(np.zeros(6), np.column_stack([eye[a], eye[r1] + eye[r2]]),
                               np.vstack([eye[a], 0.5 * (eye[r1] + eye[r2])]),
                               -np.array([s[a], 0.5 * (s[r1] + s[r2])]), key="isotropic")
        else:
            ctrl = StepControl(np.zeros(6), eye[:, [0, 1, 2] + cols], eye[[0, 1, 2] + rows],
                               -s[[0, 1, 2] + rows], key="isotropic")
        rec.add(drv.step(ctrl))


def _triaxial(drv: PointDriver, rec: _Recorder, stage: Stage, a: int, opt: DriverOptions,
              origin: float, k: int) -> None:
    """Strain increments towards the target; the last one lands on it exactly."""
    drained = stage.type == "drained"
    q0, _, confining = _soil_q_p(drv, a)
    if drained and not confining > 0:
        raise DriverError(f"drained stage {k} starts with a lateral stress of {confining!r} Pa")
    eps_now = -drv.strain[a] - origin
    if stage.q is not None:
        sign = 1.0 if stage.q > q0 else -1.0
        if stage.q == q0:
            return
    else:
        sign = 1.0 if stage.eps_a > eps_now else -1.0
        if stage.eps_a == eps_now:
            return
    d = sign * stage.d_eps
    key = f"{stage.type}{'' if sign > 0 else ':extension'}"

    def control(d_eps):
        if drained:
            return drained_control(a, d_eps, confining, opt, key=key)
        return undrained_control(a, d_eps, opt, key=key)

    q_best = q0
    for _ in range(stage.max_steps):
        eps_now = -drv.strain[a] - origin
        if stage.eps_a is not None:
            left = stage.eps_a - eps_now
            if abs(left) <= 1e-9 * stage.d_eps:
                return
            # Whole increments (the strain is their sum, as in the other tests), and a
            # last, shorter one if the target is not a whole number of them away.
            short = abs(left) < stage.d_eps * (1.0 - 1e-9)
            rec.add(drv.step(control(left if short else d)))
            continue
        snap = drv.snapshot()
        infos = drv.step(control(d))
        q, _, _ = _soil_q_p(drv, a)
        if sign * (q - stage.q) < 0.0:
            rec.add(infos)
            q_best = max(q_best, q) if sign > 0 else min(q_best, q)
            if sign * (q_best - q) > 0.05 * abs(q_best - q0):  # past a peak, not there
                raise ConvergenceError(
                    f"q = {stage.q!r} Pa is not reached: the deviator peaked at "
                    f"{q_best:.6g} Pa and is falling (axial strain {eps_now:.4g})")
            continue
        # Crossed (or reached) the target: take the increment back, land on it.
        drv.restore(snap)
        try:
            infos = drv.step(deviator_control(a, stage.q, opt, confining if drained else None,
                                              key=f"{key}:target"))
        except ConvergenceError as exc:
            raise ConvergenceError(f"could not land on q = {stage.q!r} Pa: {exc}") from None
        rec.add(infos)
        return
    target = f"q = {stage.q!r} Pa" if stage.q is not None else f"eps_a = {stage.eps_a!r}"
    raise ConvergenceError(f"{target} is not reached in max_steps = {stage.max_steps} "
                           f"increments of d_eps = {stage.d_eps!r}")
