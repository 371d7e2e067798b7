"""Model runs of the laboratory tests, in worker processes.

A test's run (:class:`RunSpec`, :func:`run_spec`) starts from the model e0 whose void
ratio after the isotropic compression to p0 is the laboratory one (:func:`model_e0`, in
the domain of eq. 20) and follows the test's path with the material-point drivers
(:func:`simulate`); :class:`ModelRunner` runs the tasks in order, in spawned processes with
one Numba thread each, so that the results do not depend on the number of jobs.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context

import numpy as np

from h3d_fenicsx.law.parameters import E0_MAX, E0_MIN, H3DParameters
from h3d_fenicsx.point.calibrate.settings import N_ISO, CalibrationError, FitSettings
from h3d_fenicsx.point.calibrate.targets import ObjectiveOptions, Target


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """What one model run of a test needs (picklable, no arrays).

    Attributes:
        name: The test's name (for messages).
        kind: Test type.
        p0: Starting (confining) pressure, Pa.
        e_lab: Void ratio at the start of the test (after consolidation).
        eps_max: Final axial strain of the model run (its own logarithmic measure).
        p_max: Final pressure of the compression tests (Pa), else 0.
        d_eps: Axial strain increment (logarithmic) beyond ``eps_start``.
        d_eps_start: Axial strain increment up to ``eps_start``.
        eps_start: Axial strain of the first, finer part of the run (0: none).
        orientations: Orientation set of the run.
        axisymmetric: Use the axisymmetric fast path (``axisym:`` sets only).
        n_iso: Stress increments of the isotropic compression to p0 (oedometric: of
            the K0 start to p0, the start's vertical stress).
        sigma_v: Oedometric tests: the vertical stresses (Pa) of the branches after the
            start (loading, unloading to at least p0, reloading), else empty.
        d_ln_sigma: Oedometric tests: the largest step in ln sigma_v.
    """

    name: str
    kind: str
    p0: float
    e_lab: float
    eps_max: float
    p_max: float
    d_eps: float
    d_eps_start: float
    eps_start: float
    orientations: str
    axisymmetric: bool
    n_iso: int = N_ISO
    sigma_v: tuple[float, ...] = ()
    d_ln_sigma: float = 0.05


def _to_model_strain(eps: float, measure: str) -> float:
    return -math.log1p(-eps) if measure == "engineering" else eps


def run_spec(target: Target, opts: ObjectiveOptions, settings: FitSettings,
             orientations: str | None = None) -> RunSpec:
    """The model run that covers a test's readings.

    Triaxial runs go to the largest reading's axial strain (in the model's logarithmic
    measure), in increments ``d_eps_start`` up to ``eps_start`` and ``d_eps`` beyond (a
    whole number of each); compression tests to the largest p.
    """
    t = target.test
    oset = settings.orientations if orientations is None else orientations
    axi = oset.startswith("axisym")
    d_eps, d0, e_start = settings.d_eps, settings.d_eps_start, settings.eps_start
    if t.kind in ("drained", "undrained"):
        # to the end of the range if the readings go beyond it (the report's strains)
        lab_max = float(np.max(t.eps_a))
        e_model = _to_model_strain(min(max(target.x_max, lab_max), opts.eps_range[1]),
                                   opts.strain_measure)
        if e_start > 0.0 and e_model > e_start:
            eps_max = e_start + d_eps * math.ceil((e_model - e_start) / d_eps - 1e-9)
        else:
            e_start = 0.0
            eps_max = d_eps * math.ceil(e_model / d_eps - 1e-9)
        p_max = 0.0
    else:
        eps_max, p_max, e_start = 0.0, float(target.x_max), 0.0
    return RunSpec(t.name, t.kind, float(t.p0), float(t.e0), float(eps_max), p_max,
                   float(d_eps), float(d0), float(e_start), oset, axi, settings.n_iso,
                   oedometer_targets(t) if t.kind == "oedometric" else ())


def oedometer_targets(test) -> tuple[float, ...]:
    """The branch ends of an oedometric test (Pa) after its start at ``test.p0``: the
    largest sigma_v of a loading branch, the smallest of an unloading one but not below
    the start (unloading stops at 25 kPa, where the sand's stiffness is still finite)."""
    out: list[float] = []
    for k in np.unique(test.branch):
        sv = test.sigma_v[test.branch == k]
        loading = k % 2 == 1
        end = float(sv.max()) if loading else max(float(sv.min()), test.p0)
        if (loading and end > (out[-1] if out else test.p0)) or (not loading and out
                                                                 and end < out[-1]):
            out.append(end)
    return tuple(out)


def _worker_init() -> None:
    """Each worker process: one Numba thread (set before Numba is first imported)."""
    os.environ["NUMBA_NUM_THREADS"] = "1"
    try:
        import numba

        numba.set_num_threads(1)
    except Exception:  # pragma: no cover - numba missing is reported by the run itself
        pass


class _DomainError(Exception):
    pass


def start_run(material, spec: RunSpec, options=None):
    """The start of a test's run from the unloaded state: the isotropic compression to
    p0, or for an oedometric test the K0 start to the vertical stress p0 (its
    ``results`` record, with ``.e``, ``.state``, ``.end_strain`` and ``.meta``)."""
    from h3d_fenicsx.point.laboratory import isotropic_compression
    from h3d_fenicsx.point.oedometer import oedometric_sigma_v

    if spec.kind == "oedometric":
        return oedometric_sigma_v(material, (), sigma_start=spec.p0, n_start=spec.n_iso,
                                  options=options).results
    return isotropic_compression(material, spec.p0, spec.n_iso, options=options)


def model_e0(params: H3DParameters, spec: RunSpec, options=None):
    """The model's initial e0 whose void ratio after isotropic compression to p0 is e_lab
    (oedometric tests: after the K0 start to the vertical stress p0, :func:`start_run`).

    A scalar root find on ``g(e0) = e_after(e0) - e_lab`` in the domain of eq. (20),
    [E0_MIN, E0_MAX]: ``e_after`` is the model's void ratio after its isotropic
    compression to p0 (``n_iso`` stress increments), which grows with e0 with a slope
    close to 1 (the compression is small). Secant steps from ``e_lab`` (usually three
    compressions to 1e-10), bracketed by :func:`scipy.optimize.brentq` if they do not
    converge; deterministic (it depends on the inputs only).

    Returns:
        ``(e0_model, material, iso_results)``.

    Raises:
        _DomainError: the preimage lies outside the domain (the message names the test and
            the value).
    """
    from scipy.optimize import brentq

    from h3d_fenicsx.point.laboratory import make_h3d_material

    cache: dict[float, tuple] = {}

    def iso(e0):
        e0 = float(e0)
        if e0 not in cache:
            m = make_h3d_material(params.with_overrides(e0=e0))
            res = start_run(m, spec, options)
            if "failed" in res.meta:
                raise RuntimeError(f"test {spec.name}: isotropic compression to {spec.p0:g} Pa "
                                   f"failed: {res.meta['failed']}")
            cache[e0] = (m, res)
        return cache[e0]

    def g(e0):
        return float(iso(e0)[1].e[-1]) - spec.e_lab

    def above():
        msg = (f"test {spec.name}: the laboratory e0 = {spec.e_lab:.4f} needs a model e0 above "
               f"{E0_MAX:.5f}, the upper end of the model's domain (eq. 20)")
        try:  # the largest void ratio the model reaches after compression to p0
            msg += (f": after compression to p0 = {spec.p0 / 1e3:g} kPa the model reaches at "
                    f"most e = {g(E0_MAX) + spec.e_lab:.4f}")
        except Exception:  # the hexagons at the end of the domain may not hold p0 at all
            pass
        return _DomainError(msg)

    if spec.e_lab > E0_MAX:
        raise above()
    x0 = max(spec.e_lab, E0_MIN)
    g0 = g(x0)
    if g0 > 0.0:
        raise _DomainError(f"test {spec.name}: the laboratory e0 = {spec.e_lab:.4f} needs a model "
                           f"e0 below {E0_MIN:.5f}, the lower end of the model's domain (eq. 20)")
    tol = 1e-10
    if abs(g0) <= tol:
        return (x0, *iso(x0))
    # secant steps (slope ~ 1), kept inside the domain
    xa, ga = x0, g0
    xb = min(x0 - g0, E0_MAX)
    for _ in range(6):
        gb = g(xb)
        if abs(gb) <= tol:
            return (xb, *iso(xb))
        if gb == ga:
            break
        xn = xb - gb * (xb - xa) / (gb - ga)
        if not (E0_MIN <= xn <= E0_MAX):
            break
        xa, ga, xb = xb, gb, xn
    # bracketed fallback
    lo, hi = x0, x0
    while True:
        hi = min(hi + max(2.0 * abs(g0), 1e-4), E0_MAX)
        if g(hi) >= 0.0:
            break
        if hi >= E0_MAX:
            raise above()
        lo = hi
    root = brentq(g, lo, hi, xtol=1e-12, rtol=4 * np.finfo(float).eps)
    return (root, *iso(root))


def simulate(spec: RunSpec, param_dict: dict) -> dict:
    """One model run of a test (worker function; never raises).

    Returns:
        A dict with ``eps_a``, ``q``, ``p``, ``eps_v``, ``e`` (arrays, the model's own
        logarithmic strains, counted from the start of the test), ``e0_model``,
        ``domain`` (None, or the message when the laboratory e0 had no preimage and the
        run started from the end of the domain), ``failed`` (None or the driver's
        reason), ``error`` (an exception message: nothing could be run), ``wall_s``.
    """
    t0 = time.perf_counter()
    try:
        from h3d_fenicsx import point as dr

        params = H3DParameters.from_dict(param_dict)
        params = params.with_overrides(orientations=spec.orientations)
        opt = dr.DriverOptions(axisymmetric=spec.axisymmetric, stop_on_failure=True)
        domain = None
        try:
            e0m, material, iso = model_e0(params, spec, opt)
        except _DomainError as exc:
            domain = str(exc)
            e0m = E0_MAX if "above" in domain else E0_MIN
            material = dr.make_h3d_material(params.with_overrides(e0=e0m))
            iso = start_run(material, spec, opt)
        failed = iso.meta.get("failed")
        if spec.kind in ("drained", "undrained"):
            fn = dr.drained_triaxial if spec.kind == "drained" else dr.undrained_triaxial
            kw = {"confining": spec.p0} if spec.kind == "drained" else {}
            legs = [(spec.eps_max, spec.d_eps)]
            if spec.eps_start > 0.0:
                legs = [(spec.eps_start, spec.d_eps_start),
                        (spec.eps_max - spec.eps_start, spec.d_eps)]
            parts, state, strain = [], iso.state, iso.end_strain
            for eps, d in legs:
                res = fn(material, state, eps, d, options=opt, strain=strain, **kw)
                parts.append(res)
                state, strain = res.state, res.end_strain
                failed = res.meta.get("failed")
                if failed:
                    break
            out = _join(parts)
        elif spec.kind == "isotropic":
            res = dr.isotropic_compression(material, spec.p_max, 50, state=iso.state,
                                           options=opt, strain=iso.end_strain)
            failed = res.meta.get("failed")
            out = dict(eps_a=res.eps_a, q=res.q, p=res.p, eps_v=res.eps_v, e=res.e)
        else:  # oedometric, by sigma_v: the start again (deterministic), then the branches
            from h3d_fenicsx.point.oedometer import oedometric_sigma_v

            material = dr.make_h3d_material(params.with_overrides(e0=e0m))
            oed = oedometric_sigma_v(material, spec.sigma_v, sigma_start=spec.p0,
                                     d_ln_sigma=spec.d_ln_sigma, n_start=spec.n_iso,
                                     options=opt)
            res = oed.results
            failed = res.meta.get("failed")
            out = dict(eps_a=res.eps_a, q=res.q, p=res.p, eps_v=res.eps_v, e=res.e,
                       sigma_v=1e3 * oed.sigma_v_kpa, branch=oed.branch.astype(np.float64))
        out = {k: np.asarray(v, dtype=np.float64) for k, v in out.items()}
        out.update(e0_model=float(e0m), domain=domain, failed=failed, error=None,
                   wall_s=time.perf_counter() - t0)
        return out
    except Exception as exc:  # a trial point that cannot be run at all
        return dict(error=f"{type(exc).__name__}: {exc}", failed=None, domain=None,
                    e0_model=math.nan, wall_s=time.perf_counter() - t0)


def _join(parts) -> dict[str, np.ndarray]:
    """Records of consecutive runs as one (strains continued from the previous end)."""
    out = {}
    for k in ("eps_a", "q", "p", "eps_v", "e"):
        arrs, off = [], 0.0
        for i, r in enumerate(parts):
            v = np.asarray(getattr(r, k), dtype=np.float64)
            if k in ("eps_a", "eps_v"):
                v = v + off
                off = float(v[-1])
            arrs.append(v if i == 0 else v[1:])
        out[k] = np.concatenate(arrs)
    return out


def _simulate_task(task):
    return simulate(*task)


class ModelRunner:
    """Runs :func:`simulate` tasks in order, in worker processes (``jobs > 1``) or here.

    Worker processes are started with the ``spawn`` method and one Numba thread each
    (:func:`_worker_init`). Results come back in the order of the tasks.
    """

    def __init__(self, jobs: int = 1):
        if not (isinstance(jobs, int) and jobs >= 1):
            raise CalibrationError(f"--jobs {jobs!r} is not allowed: it must be an integer >= 1")
        self.jobs = jobs
        self._pool: ProcessPoolExecutor | None = None

    def __enter__(self) -> ModelRunner:
        if self.jobs > 1:
            self._pool = ProcessPoolExecutor(max_workers=self.jobs, mp_context=get_context("spawn"),
                                             initializer=_worker_init)
        return self

    def __exit__(self, *exc) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def map(self, tasks: Sequence[tuple[RunSpec, dict]]) -> list[dict]:
        if self._pool is None:
            return [simulate(*t) for t in tasks]
        return list(self._pool.map(_simulate_task, tasks, chunksize=1))
