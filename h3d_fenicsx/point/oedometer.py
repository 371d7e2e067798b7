"""The oedometric test controlled by the vertical stress, as an oedometer runs it.

The lateral strains are zero (a rigid ring); the vertical stress ``sigma_v`` is the
controlled quantity: each step finds the axial strain increment (and, off the
axisymmetric path, the shear strains with zero shear stresses) that makes ``sigma_v``
its target (:func:`~h3d_fenicsx.point.controls.oedometric_control`). The test is

1. a start to ``sigma_start`` (default 25 kPa): ``"oedometric"`` (K0 start, lateral
   strains zero from the unloaded state, ``n_start`` equal stress increments) or
   ``"isotropic"`` (isotropic compression to ``sigma_start``, then the ring);
2. branches to each target of ``sigma_v`` in turn (loading, unloading, reloading), in
   steps equally spaced in ln sigma_v, at most ``d_ln_sigma`` each, the last one on
   the target exactly.

The void ratio at the end of the start is the one compared with the laboratory's at
``sigma_start``: :func:`h3d_fenicsx.point.calibrate.runs.model_e0` chooses the law's
``e0`` so that they agree. Conventions of :mod:`h3d_fenicsx.point.driver`; the results
are reported in the oedometer's units (:class:`OedometerResults`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from h3d_fenicsx.law.material import Material
from h3d_fenicsx.point.controls import _lateral, oedometric_control
from h3d_fenicsx.point.driver import (
    DriverError,
    DriverOptions,
    PointDriver,
    PointResults,
    _check_axis,
    _check_count,
    _check_positive,
    _Recorder,
    _run_steps,
)
from h3d_fenicsx.point.laboratory import isotropic_compression

__all__ = ["SIGMA_START", "START_MODES", "OedometerResults", "branch_changes",
           "branch_curve", "oedometric_sigma_v",
           "parse_sigma_v", "plot_oedometer"]

#: Vertical stress (Pa) of the start of the comparison: below it the laboratory readings
#: include the seating of the specimen, and the sand's stiffness is finite above it.
SIGMA_START = 25e3
#: The starts of :func:`oedometric_sigma_v`.
START_MODES = ("oedometric", "isotropic")


@dataclass
class OedometerResults:
    """The record of an oedometric test, in the oedometer's units (compression positive).

    One entry per committed step, entry 0 the unloaded state (K0 start) or the end of
    the isotropic start.

    Attributes:
        sigma_v_kpa: Vertical stress (kPa).
        sigma_h_kpa: Lateral stress, the mean of the two (kPa).
        k0: ``sigma_h / sigma_v`` (NaN where sigma_v = 0).
        eps_a_pct: Axial strain from the unloaded state (%; the law's own, logarithmic,
            measure); it is also the volumetric strain (the lateral strains are zero
            on the ring).
        e: Void ratio (None if the law does not provide one).
        branch: 0 for the start, then 1, 2, ... for the branches to the targets.
        targets_kpa: The targets of the branches (kPa).
        results: The driver's full record (``stage`` = ``branch``).
    """

    sigma_v_kpa: np.ndarray
    sigma_h_kpa: np.ndarray
    k0: np.ndarray
    eps_a_pct: np.ndarray
    e: np.ndarray | None
    branch: np.ndarray
    targets_kpa: tuple[float, ...]
    results: PointResults

    def at_branch_ends(self) -> np.ndarray:
        """Indices of the last entry of the start and of each branch."""
        b = self.branch
        return np.flatnonzero(np.r_[b[1:] != b[:-1], True])

    def columns(self) -> dict[str, np.ndarray]:
        """The CSV columns, in order: the oedometer's, then the driver's full record."""
        n = len(self.branch)
        cols = {"step": np.arange(n), "branch": self.branch, "sigma_v_kPa": self.sigma_v_kpa,
                "eps_a_pct": self.eps_a_pct,
                "e": self.e if self.e is not None else np.full(n, np.nan),
                "sigma_h_kPa": self.sigma_h_kpa, "K0": self.k0}
        for k, v in self.results.columns().items():
            if k not in cols and k != "stage":
                cols[k] = v
        return cols

    def to_csv(self, path) -> Path:
        """Write :meth:`columns` as CSV (``%.17g``); return the path."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        cols = self.columns()
        with path.open("w") as f:
            f.write(",".join(cols) + "\n")
            for i in range(len(self.branch)):
                f.write(",".join(f"{cols[k][i]:.17g}" for k in cols) + "\n")
        return path


def branch_curve(x, y, branch, k: int) -> tuple[np.ndarray, np.ndarray]:
    """The readings ``(x, y)`` of branch ``k``, led by the last reading of the branch before
    it (the turning point, which belongs to both)."""
    x, y, b = (np.asarray(v) for v in (x, y, branch))
    idx = np.flatnonzero(b == k)
    before = np.flatnonzero(b == k - 1)
    if len(before):
        idx = np.r_[before[-1], idx]
    return x[idx], y[idx]


def branch_changes(sigma_v_kpa, e, branch, low: float = 25.0, high: float = 400.0
                   ) -> tuple[float, float, float]:
    """The oedometer's measures of a record with branches (laboratory or model).

    Returns:
        ``(de_load, de_unload, recovered)``: the fall of e from ``low`` to ``high`` kPa on
        the first loading branch, its rise from ``high`` back to ``low`` on the first
        unloading branch (NaN without one), and their ratio, the recovered fraction; the
        void ratio is interpolated linearly in the readings (NaN outside them; a branch
        ending within 1e-6, relative, of ``low`` or ``high`` reaches it: a model branch may
        end a few mPa short of its target).
    """
    sv, e, b = (np.asarray(v, dtype=np.float64) for v in (sigma_v_kpa, e, branch))
    first = int(b[b > 0].min()) if np.any(b > 0) else 1

    def at(k: int, s: float) -> float:
        x, y = branch_curve(sv, e, b, k)
        tol = 1e-6 * abs(s)  # the driver meets a target to its relative tolerance
        if len(x) < 2 or not (x.min() - tol <= s <= x.max() + tol):
            return math.nan
        order = np.argsort(x, kind="stable")
        return float(np.interp(s, x[order], y[order]))

    de_load = at(first, low) - at(first, high)
    de_unload = at(first + 1, low) - at(first + 1, high)
    return de_load, de_unload, de_unload / de_load if de_load else math.nan


def plot_oedometer(runs: Sequence[OedometerResults], path, labels: Sequence[str] | None = None,
                   lab: Sequence[tuple[np.ndarray, np.ndarray] | None] | None = None,
                   title: str | None = None) -> Path:
    """Save e against ln sigma_v (with laboratory points ``lab[i] = (sigma_v_kpa, e)``),
    the axial strain and K0 against sigma_v, as a PNG; return the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(1, 3, figsize=(14, 4.3))
    labels = list(labels) if labels is not None else [None] * len(runs)
    lab = list(lab) if lab is not None else [None] * len(runs)
    for i, (r, name, pts) in enumerate(zip(runs, labels, lab, strict=True)):
        color = f"C{i % 10}"
        keep = r.branch > 0  # from the start on, as compared
        if r.e is not None:
            ax[0].semilogx(r.sigma_v_kpa[keep], r.e[keep], color=color, label=name)
        if pts is not None:
            ax[0].semilogx(pts[0], pts[1], "o", ms=3, mfc="none", color=color)
        ax[1].plot(r.sigma_v_kpa, r.eps_a_pct, color=color, label=name)
        ax[2].plot(r.sigma_v_kpa[1:], r.k0[1:], color=color, label=name)
    ax[0].set(xlabel="vertical stress sigma_v (kPa)", ylabel="void ratio e",
              title="lines: model; circles: laboratory" if any(p is not None for p in lab)
              else None)
    from matplotlib.ticker import NullFormatter

    ax[0].xaxis.set_minor_formatter(NullFormatter())  # the decades only: no overlap
    ax[1].set(xlabel="vertical stress sigma_v (kPa)", ylabel="axial strain (%)")
    ax[1].invert_yaxis()
    ax[2].set(xlabel="vertical stress sigma_v (kPa)", ylabel="K0 = sigma_h / sigma_v")
    for a in ax:
        a.grid(True, which="both", alpha=0.3)
    if any(lb is not None for lb in labels):
        ax[0].legend(fontsize=7)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def parse_sigma_v(spec: str | Sequence[float]) -> tuple[float, ...]:
    """``"25,400,25,400"`` (kPa) -> the targets in Pa (each finite and > 0)."""
    items = spec.split(",") if isinstance(spec, str) else list(spec)
    out = []
    for item in items:
        try:
            v = float(item)
        except (TypeError, ValueError):
            raise DriverError(f"sigma_v = {spec!r} is not understood: give vertical stresses "
                              "in kPa separated by commas, e.g. 25,400,25,400") from None
        out.append(_check_positive("sigma_v", v, " kPa") * 1e3)
    if not out:
        raise DriverError(f"sigma_v = {spec!r} is empty: give at least one vertical stress")
    return tuple(out)


def _branch_levels(s_from: float, s_to: float, d_ln: float) -> np.ndarray:
    """The step targets from ``s_from`` to ``s_to`` (Pa), equally spaced in ln sigma."""
    if s_from <= 0.0:
        raise DriverError("a branch cannot start at sigma_v = 0 (use the start)")
    span = math.log(s_to / s_from)
    n = max(1, math.ceil(abs(span) / d_ln - 1e-9))
    levels = s_from * np.exp(span * np.arange(1, n + 1) / n)
    levels[-1] = s_to  # exactly on the target
    return levels


def oedometric_sigma_v(material: Material, sigma_v: Sequence[float],
                       sigma_start: float = SIGMA_START, start: str = "oedometric",
                       d_ln_sigma: float = 0.05, n_start: int = 20, axis: str = "x1",
                       options: DriverOptions | None = None) -> OedometerResults:
    """Oedometric test controlled by the vertical stress (lateral strains zero).

    Args:
        material: Any :class:`Material`, from its unloaded state.
        sigma_v: Targets of the branches (Pa, compression positive, each > 0), e.g.
            ``(400e3, 25e3, 400e3)`` for loading, unloading and reloading after the
            start (empty: the start only); consecutive targets must differ.
        sigma_start: Vertical stress of the start (Pa), > 0.
        start: ``"oedometric"`` (K0 start from the unloaded state) or ``"isotropic"``.
        d_ln_sigma: Largest step in ln sigma_v on the branches, in (0, 1].
        n_start: Equal stress increments of the start.
        axis: The vertical axis.
        options: :class:`DriverOptions`.

    Returns:
        :class:`OedometerResults`.

    Raises:
        DriverError: a bad input (named); ConvergenceError: a step did not converge
            (unless ``options.stop_on_failure``, then the record stops there with the
            reason in ``results.meta["failed"]``).
    """
    a = _check_axis(axis)
    sigma_start = _check_positive("sigma_start", sigma_start, " Pa")
    targets = tuple(_check_positive("sigma_v", s, " Pa") for s in sigma_v)
    for s0, s1 in zip((sigma_start, *targets), targets, strict=False):
        if s0 == s1:
            raise DriverError(f"sigma_v = {s1!r} Pa repeats the previous value: each branch "
                              "must change the vertical stress")
    if start not in START_MODES:
        raise DriverError(f"start = {start!r} is not allowed: use {' or '.join(START_MODES)}")
    if not (math.isfinite(d_ln_sigma) and 0.0 < d_ln_sigma <= 1.0):
        raise DriverError(f"d_ln_sigma = {d_ln_sigma!r} is not allowed: it must be in (0, 1]")
    n_start = _check_count("n_start", n_start)
    opt = options or DriverOptions()
    state = strain = None
    if start == "isotropic":
        iso = isotropic_compression(material, sigma_start, n_start, options=opt, axis=axis)
        if "failed" in iso.meta:
            raise DriverError(f"the isotropic start to {sigma_start:g} Pa failed: "
                              f"{iso.meta['failed']}")
        state, strain = iso.state, iso.end_strain
    drv = PointDriver(material, state, opt, strain)
    meta = {"sigma_v": targets, "sigma_start": sigma_start, "start": start,
            "d_ln_sigma": d_ln_sigma, "n_start": n_start, **material.describe()}
    rec = _Recorder(drv, "oedometric", axis, meta)
    branch = [0]

    def steps():
        if start == "oedometric":
            for i in range(1, n_start + 1):
                branch.append(0)
                yield oedometric_control(a, sigma_start * i / n_start, opt, key="oed-start")
        previous = sigma_start
        for k, s in enumerate(targets, start=1):
            key = "oed-load" if s > previous else "oed-unload"  # predictor per direction
            for level in _branch_levels(previous, s, d_ln_sigma):
                branch.append(k)
                yield oedometric_control(a, float(level), opt, key=key)
            previous = s

    _run_steps(drv, rec, steps())
    res = rec.results()
    res.stage = np.array(branch[:len(res.eps_a)], dtype=np.int64)
    return _oedometer_view(res, a, targets)


def _oedometer_view(res: PointResults, a: int, targets: tuple[float, ...]) -> OedometerResults:
    """The driver's record in the oedometer's units."""
    r1, r2 = _lateral(a)
    sv = res.stress[:, a] + 0.0  # + 0.0: no -0 in the CSV
    sh = 0.5 * (res.stress[:, r1] + res.stress[:, r2]) + 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        k0 = np.where(sv != 0.0, sh / np.where(sv != 0.0, sv, 1.0), np.nan)
    return OedometerResults(sigma_v_kpa=sv / 1e3, sigma_h_kpa=sh / 1e3, k0=k0,
                            eps_a_pct=100.0 * res.strain[:, a] + 0.0, e=res.e, branch=res.stage,
                            targets_kpa=tuple(t / 1e3 for t in targets), results=res)

