"""Benchmark of the 3D-H kernel (not a test): throughput per active meso-structure, memory.

Only *active* meso-structures count: those with at least one hexagon not buckled. A
buckled meso-structure carries no stress and the kernel does not update it, so
counting it as an update would inflate the rate by whatever fraction has buckled.
One *update* is one sub-step of one active meso-structure (localisation, both hexagons,
contact law, meso-stress (17) and the average (16)); the runs use one sub-step.

Two fixed states of one material point, each copied to every point of the batch
(default parameters and orientation set unless given):
  * ``elastic``: the isotropic state at 200 kPa (every contact elastic);
  * ``sliding``: the state of the drained triaxial test at 200 kPa (the package's
    material-point driver, axial increments of 1e-4, events committed) at
    eps_a = 3 %; its buckled and sliding fractions are printed.
The timed increment continues each state's path (the isotropic increment; the last
axial step of the drained test). Each is timed stress-only and with the tangent; the
NumPy reference (:mod:`h3d_fenicsx.law.kernel_numpy`, stress only) on the elastic state
in the same run. Rates use the process CPU time (the kernel is serial), so other jobs
sharing the cores do not inflate or deflate them; the figure is the median over the
repetitions. Threads: the wall time of the thread-parallel loop over
the points (``H3DMaterial(threads=True)``, ``NUMBA_NUM_THREADS`` threads) against the
serial one, on the sliding state with the tangent. The last line is JSON (``--json``
prints only it): M active updates per second and core, the memory of the state, the
number of threads and their speed-up.

With ``--renewal turnover`` the states are those of that law, and the renewal
(once per committed step) is timed on the sliding state: key ``renewal`` of the JSON line,
M active meso-structures renewed per second and core.

Usage: python demos/benchmark_kernel.py [--points N] [--repeat R] [--json] [law options]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time

import numba
import numpy as np

from h3d_fenicsx import point as drivers
from h3d_fenicsx.law import kernel as _k
from h3d_fenicsx.law.h3d import H3DMaterial
from h3d_fenicsx.law.kernel_numpy import numpy_update
from h3d_fenicsx.law.parameters import add_arguments, from_args

#: Targets of the kernel (M active updates / s / core; NumPy ratio on the elastic state).
TARGETS = {"elastic_stress": 35.0, "elastic_tangent": 15.0, "sliding_stress": 12.0,
           "sliding_tangent": 8.0, "numpy_ratio": 15.0}
P0 = 200e3
EPS_A = 0.03
D_EPS = 1e-4


def make_states(mat):
    """``[(label, state[1, m], increment[6]), ...]`` for the two fixed states."""
    kept = {}

    def keep(step, driver):
        kept[step] = driver.state.copy()

    opt = drivers.DriverOptions(on_step=keep)
    res = drivers.isotropic_then_drained(mat, P0, EPS_A, D_EPS, options=opt)
    iso = res.initial_state.reshape(1, -1).copy()
    last = max(kept)
    end = kept[last]
    # strain (tension positive) is stored at [1:7] of every layout: the last step's increment
    de_shear = end[0, 1:7] - kept[last - 1][0, 1:7]
    de_iso = np.array([-1e-6, -1e-6, -1e-6, 0.0, 0.0, 0.0])
    return [("elastic", iso, de_iso), ("sliding", end, de_shear)]


def active_count(mat, state):
    """Active (not wholly buckled) meso-structures of every point of ``state``."""
    ms = mat.meso_state(state)
    return int(np.sum(~(ms["buckled_a"] & ms["buckled_b"])))


def _median_cpu(fun, repeat):
    cpu, wall = [], []
    for _ in range(repeat):
        c0, w0 = time.process_time(), time.perf_counter()
        fun()
        cpu.append(time.process_time() - c0)
        wall.append(time.perf_counter() - w0)
    return statistics.median(cpu), statistics.median(wall)


def time_kernel(mat, state, de, n, repeat, tangent):
    """(M active updates / s / core, same per wall second) of ``n`` copies of ``state``."""
    s0 = np.ascontiguousarray(np.repeat(state, n, axis=0))
    dep = np.ascontiguousarray(np.tile(de, (n, 1)))
    out, stress = np.empty_like(s0), np.zeros((n, 6))
    tg = np.zeros((n, 6, 6)) if tangent else None
    mat.update(dep, s0, stress, tg, out)  # compile / warm up
    cpu, wall = _median_cpu(lambda: mat.update(dep, s0, stress, tg, out), repeat)
    active = active_count(mat, s0)
    return active / cpu / 1e6, active / wall / 1e6


def time_renewal(mat, state, n, repeat):
    """M active meso-structures per second and core of the renewal, on fresh
    copies (a renewal consumes its drive: a second call on the same state does nothing)."""
    s0 = np.ascontiguousarray(np.repeat(state, n, axis=0))
    # the drive: the strain of the last step, as after a committed step
    k = mat.orientations.size
    ref = mat._wofs + k
    copies = [s0.copy() for _ in range(repeat + 1)]
    for c in copies:
        c[:, ref:ref + 6] = c[:, 1:7] - 1e-4 * np.array([-1.0, 0.45, 0.45, 0, 0, 0])
    mat.commit_renewal(copies[-1])  # compile / warm up
    it = iter(copies)
    cpu, _ = _median_cpu(lambda: mat.commit_renewal(next(it)), repeat)
    return active_count(mat, s0) / cpu / 1e6


def time_numpy(mat, state, de, n, repeat):
    """M active updates / s / core of the NumPy reference, one point at a time."""
    p, o = mat.params, mat.orientations
    args = (o.mandel_rotations(), o.weights, p.kn, p.kt, p.tan_phi_g, 2 * p.r_g)
    # the reference knows the published layout only: the meso-structures (with the
    # renewal, the isotropic state still has the set's weights)
    s = np.ascontiguousarray(state[0, :_k.NX + _k.NF * o.size])
    numpy_update(de, s, *args)

    def run():
        for _ in range(n):
            numpy_update(de, s, *args)

    cpu, _ = _median_cpu(run, repeat)
    return n * active_count(mat, state) / cpu / 1e6


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=256, help="quadrature points per update call")
    ap.add_argument("--repeat", type=int, default=7, help="timed repetitions (median kept)")
    ap.add_argument("--numpy-points", type=int, default=8, help="points for the NumPy version")
    ap.add_argument("--json", action="store_true", help="print only the final JSON line")
    add_arguments(ap)
    args = ap.parse_args(argv)
    say = (lambda *a, **k: None) if args.json else print
    par = from_args(args)
    mat = H3DMaterial(par, event_mode=True, n_substeps=1)
    k, n = mat.orientations.size, args.points
    nbytes = 8 * mat.state_size
    say(f"orientation set {par.orientations!r} -> {mat.orientations.name!r}: {k} meso-structures"
        f" per point, {n} points per call, 1 sub-step, median of {args.repeat}")
    say(f"state: {mat.state_size} doubles = {nbytes / 1024:.1f} KiB per point "
        f"({(mat.state_size - _k.NX) / k:.2f} doubles per meso-structure; state0 + state1: "
        f"{2 * nbytes / 1024:.1f} KiB)")
    result = {}
    for label, s, de in make_states(mat):
        q = mat.quantities(s)
        sig = mat.stress_of(s)[0]
        act = active_count(mat, s)
        say(f"\n[{label}] p = {-sig[:3].mean() / 1e3:.1f} kPa, q = {(sig[1] - sig[0]) / 1e3:.1f}"
            f" kPa; buckled {q['buckled_fraction'][0]:.3f}, sliding "
            f"{q['sliding_fraction'][0]:.3f} (weighted); active {act} of {k} meso-structures")
        for mode in ("stress", "tangent"):
            rate, wall = time_kernel(mat, s, de, n, args.repeat, mode == "tangent")
            result[f"{label}_{mode}"] = rate
            say(f"  numba {mode:8s}: {rate:7.2f} M active updates/s/core ({wall:.2f} wall), "
                f"{rate * 1e6 / max(act, 1):9.0f} points/s/core")
        if label == "elastic":
            rate = time_numpy(mat, s, de, max(1, args.numpy_points), max(1, args.repeat // 2))
            result["numpy_stress"] = rate
            say(f"  numpy stress  : {rate:7.2f} M active updates/s/core")
        if label == "sliding" and mat.renews:
            rate = time_renewal(mat, s, n, args.repeat)
            result["renewal"] = rate
            say(f"  renewal       : {rate:7.2f} M active meso-structures renewed/s/core (once "
                f"per step, after the events)")
    # threads: the same batch, wall time, serial against NUMBA_NUM_THREADS threads
    s, de = make_states(mat)[1][1:]
    threaded = H3DMaterial(par, event_mode=True, n_substeps=1, threads=True)
    walls = [time_kernel(m, s, de, n, args.repeat, True)[1] for m in (mat, threaded)]
    result["threads"] = numba.get_num_threads()
    result["threads_speedup"] = walls[1] / walls[0]
    say(f"\n[threads] sliding state with the tangent, {n} points: {walls[0]:.2f} M/s wall on 1 "
        f"thread, {walls[1]:.2f} on {result['threads']}: {result['threads_speedup']:.2f}x "
        "(target >= 1.8x on 2)")
    ratio = result["elastic_stress"] / result["numpy_stress"]
    say("\ntargets:")
    for key, target in TARGETS.items():
        value = ratio if key == "numpy_ratio" else result[key]
        say(f"  {key:16s} {value:8.2f} (target >= {target:g}): "
            f"{'met' if value >= target else 'NOT met'}")
    result.update(doubles_per_meso=(mat.state_size - _k.NX) / k, bytes_per_point=nbytes)
    out = {key: round(v, 3) if isinstance(v, float) else v for key, v in result.items()}
    print(json.dumps({key: out[key] for key in (
        "elastic_stress", "elastic_tangent", "sliding_stress", "sliding_tangent",
        "numpy_stress", "doubles_per_meso", "bytes_per_point", "threads", "threads_speedup")}
        | ({"renewal": out["renewal"]} if "renewal" in out else {})))
    sys.stdout.flush()


if __name__ == "__main__":
    main()
