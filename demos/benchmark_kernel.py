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
serial one, on the sliding state with the tangent (``--no-threads`` skips it).

The floor of the hardware. The algorithm's divisions and square roots are its slowest
operations and their number per update is fixed: 14 and 2 per elastic update, 44 and 8
per sliding one. A Numba loop over as many independent lanes as the state has active
meso-structures in the batch does exactly that many per lane (:func:`elastic_floor`,
:func:`sliding_floor`; compiled like the kernel, without fastmath, and vectorised by
LLVM, four lanes per AVX2 register) and is timed like the kernel. Its rate
(``elastic_floor``, ``sliding_floor``: M lanes per second and core) bounds what any
kernel doing those operations can reach on this machine; ``elastic_floor_ratio`` and
``sliding_floor_ratio`` are the kernel's time per active stress-only update over the
floor's time per lane (1 would be the floor itself).

The script uses the package's public interface only (``H3DMaterial``, ``update``,
``meso_state``, ``quantities``, ``stress_of``, ``state_size``, ``commit_renewal``, the
point drivers), so that it times other versions of the package too (``PYTHONPATH`` set
to their tree; ``demos/benchmark_compare.py`` does so). The NumPy reference knows
the state layouts ``h3d-v2`` and ``h3d-v3`` only: with another layout
(``H3DMaterial.state_layout``) that part is skipped with a note and its key is null.

With ``--renewal turnover`` the states are those of that law, and the renewal
(once per committed step, driven by the strain of the timed increment) is timed on the
sliding state: key ``renewal`` of the JSON line, M active meso-structures renewed per
second and core.

The last line is JSON (``--json`` prints only it): M active updates per second and core
(``elastic_stress``, ``elastic_tangent``, ``sliding_stress``, ``sliding_tangent``,
``numpy_stress``), the floors and floor ratios, the state (``doubles_per_meso``: the
state's doubles per point over the meso-structures of the set, the per-point part
included; ``bytes_per_point``: 8 ``state_size``, one buffer), the number of threads and
their speed-up (null with ``--no-threads``).

Usage: python demos/benchmark_kernel.py [--points N] [--repeat R] [--json] [--no-threads]
       [law options]
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time

import numba
import numpy as np

from h3d_fenicsx.law.h3d import H3DMaterial
from h3d_fenicsx.law.parameters import add_arguments, from_args

P0 = 200e3
EPS_A = 0.03
D_EPS = 1e-4
#: The layout the NumPy reference knows (``state_layout`` starts with it).
NUMPY_LAYOUTS = ("h3d-v2", "h3d-v3")
#: Divisions and square roots per update of today's algorithm (fixed counts).
FLOOR_COUNTS = {"elastic": (14, 2), "sliding": (44, 8)}
#: The floor is compiled like the kernel: no fastmath (no reciprocal instead of a
#: division, no reassociation), NumPy's error model (no zero-division branch).
FLOOR_JIT = dict(cache=True, nogil=True, fastmath=False, error_model="numpy")


# -- the floor of the hardware ---------------------------------------------------------
# Each lane runs four independent chains (a, b, c, d), so that a division waits for the
# previous one of its chain only and the out-of-order core overlaps the chains and the
# lanes: the loop is bound by the throughput of the divider, not its latency. The maps
# a -> (a + c) / (a + 1) and a -> sqrt(a + 1/2) keep every value in [0.5, 3] (no
# denormals, no overflow); the sum is stored, so nothing is dead code.
@numba.njit(**dict(FLOOR_JIT, inline="always"))
def _div(a, c):
    return (a + c) / (a + 1.0)


@numba.njit(**dict(FLOOR_JIT, inline="always"))
def _root(a):
    return math.sqrt(a + 0.5)


@numba.njit(**dict(FLOOR_JIT, inline="always"))
def _elastic_lane(x, y):
    """14 divisions and 2 square roots."""
    a, b, c, d = x, y, x + 0.25, y + 0.75
    a, b, c, d = _div(a, 1.5), _div(b, 2.5), _div(c, 1.25), _div(d, 2.25)   # 4
    a, b, c, d = _div(a, 1.5), _div(b, 2.5), _div(c, 1.25), _div(d, 2.25)   # 8
    a, b, c, d = _div(a, 1.5), _div(b, 2.5), _div(c, 1.25), _div(d, 2.25)   # 12
    a, b = _div(a, 1.5), _div(b, 2.5)                                       # 14
    c, d = _root(c), _root(d)                                               # 2 roots
    return a + b + c + d


@numba.njit(**dict(FLOOR_JIT, inline="always"))
def _sliding_lane(x, y):
    """44 divisions and 8 square roots."""
    a, b, c, d = x, y, x + 0.25, y + 0.75
    a, b, c, d = _div(a, 1.5), _div(b, 2.5), _div(c, 1.25), _div(d, 2.25)   # 4
    a, b, c, d = _div(a, 1.5), _div(b, 2.5), _div(c, 1.25), _div(d, 2.25)   # 8
    a, b, c, d = _div(a, 1.5), _div(b, 2.5), _div(c, 1.25), _div(d, 2.25)   # 12
    a, b, c, d = _div(a, 1.5), _div(b, 2.5), _div(c, 1.25), _div(d, 2.25)   # 16
    a, b, c, d = _root(a), _root(b), _root(c), _root(d)                     # 4 roots
    a, b, c, d = _div(a, 1.5), _div(b, 2.5), _div(c, 1.25), _div(d, 2.25)   # 20
    a, b, c, d = _div(a, 1.5), _div(b, 2.5), _div(c, 1.25), _div(d, 2.25)   # 24
    a, b, c, d = _div(a, 1.5), _div(b, 2.5), _div(c, 1.25), _div(d, 2.25)   # 28
    a, b, c, d = _div(a, 1.5), _div(b, 2.5), _div(c, 1.25), _div(d, 2.25)   # 32
    a, b, c, d = _root(a), _root(b), _root(c), _root(d)                     # 8 roots
    a, b, c, d = _div(a, 1.5), _div(b, 2.5), _div(c, 1.25), _div(d, 2.25)   # 36
    a, b, c, d = _div(a, 1.5), _div(b, 2.5), _div(c, 1.25), _div(d, 2.25)   # 40
    a, b, c, d = _div(a, 1.5), _div(b, 2.5), _div(c, 1.25), _div(d, 2.25)   # 44
    return a + b + c + d


@numba.njit(**FLOOR_JIT)
def elastic_floor(x, y, out):
    """``out[i]`` from ``x[i], y[i]`` by 14 divisions and 2 square roots per lane."""
    for i in range(x.size):
        out[i] = _elastic_lane(x[i], y[i])


@numba.njit(**FLOOR_JIT)
def sliding_floor(x, y, out):
    """``out[i]`` from ``x[i], y[i]`` by 44 divisions and 8 square roots per lane."""
    for i in range(x.size):
        out[i] = _sliding_lane(x[i], y[i])


FLOORS = {"elastic": elastic_floor, "sliding": sliding_floor}


def time_floor(label, lanes, repeat):
    """M lanes / s / core of the floor ``label`` over ``lanes`` lanes (CPU time, median)."""
    rng = np.random.default_rng(12)
    x, y = rng.uniform(0.5, 1.5, lanes), rng.uniform(0.5, 1.5, lanes)
    out = np.empty(lanes)
    fun = FLOORS[label]
    fun(x, y, out)  # compile / load from the cache, warm up
    cpu, _ = _median_cpu(lambda: fun(x, y, out), repeat)
    return lanes / cpu / 1e6


# -- the kernel --------------------------------------------------------------------------
def _drivers():
    """The point drivers: the package's ``point`` namespace, or the older module."""
    try:
        from h3d_fenicsx import point
        point.DriverOptions, point.isotropic_then_drained  # noqa: B018 (present?)
        return point
    except (ImportError, AttributeError):
        from h3d_fenicsx.point import drivers
        return drivers


def has_numpy_layout(mat):
    """Whether the state is the layout the NumPy reference reads."""
    return str(getattr(mat, "state_layout", "")).startswith(NUMPY_LAYOUTS)


def make_states(mat):
    """``[(label, state[1, m], increment[6]), ...]`` for the two fixed states."""
    kept = {}

    def keep(step, driver):
        kept[step] = (driver.state.copy(), driver.strain.copy())

    drivers = _drivers()
    opt = drivers.DriverOptions(on_step=keep)
    res = drivers.isotropic_then_drained(mat, P0, EPS_A, D_EPS, options=opt)
    iso = res.initial_state.reshape(1, -1).copy()
    last = max(kept)
    end, strain = kept[last]
    # the last step's increment (the driver's total strain, tension positive)
    de_shear = strain - kept[last - 1][1]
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


def time_renewal(mat, state, de, n, repeat):
    """M active meso-structures per second and core of the renewal, on fresh copies
    of ``n`` copies of ``state`` advanced by the increment ``de`` (the drive: the
    strain since the last renewal, as after a committed step; a renewal consumes it,
    so a second call on the same state does nothing)."""
    s0 = np.ascontiguousarray(np.repeat(state, n, axis=0))
    dep = np.ascontiguousarray(np.tile(de, (n, 1)))
    s1 = np.empty_like(s0)
    mat.update(dep, s0, np.zeros((n, 6)), None, s1)
    copies = [s1.copy() for _ in range(repeat + 1)]
    mat.commit_renewal(copies[-1])  # compile / warm up
    it = iter(copies)
    cpu, _ = _median_cpu(lambda: mat.commit_renewal(next(it)), repeat)
    return active_count(mat, s1) / cpu / 1e6


def time_numpy(mat, state, de, n, repeat):
    """M active updates / s / core of the NumPy reference, one point at a time
    (layouts ``h3d-v2`` and ``h3d-v3``: the caller checks :func:`has_numpy_layout`)."""
    from h3d_fenicsx.law.kernel_numpy import numpy_update

    p, o = mat.params, mat.orientations
    args = (o.mandel_rotations(), o.weights, p.kn, p.kt, p.tan_phi_g, 2 * p.r_g)
    # the reference reads the meso-structures only (with the renewal, the isotropic
    # state still has the set's weights)
    if mat.state_layout.startswith("h3d-v2"):
        from h3d_fenicsx.law import kernel as _k
        m = _k.NX + _k.NF * o.size
    else:
        from h3d_fenicsx.law import layout
        m = layout.state_size(o.size, False)
    s = np.ascontiguousarray(state[0, :m])
    numpy_update(de, s, *args)

    def run():
        for _ in range(n):
            numpy_update(de, s, *args)

    cpu, _ = _median_cpu(run, repeat)
    return n * active_count(mat, state) / cpu / 1e6


def _positive(text):
    """argparse type: an integer >= 1."""
    try:
        value = int(text)
    except ValueError:
        value = None
    if value is None or value < 1:
        raise argparse.ArgumentTypeError(f"{text!r} is not allowed: it must be an integer >= 1")
    return value


#: Keys of the JSON line, in order (the renewal's only with ``--renewal turnover``).
JSON_KEYS = ("elastic_stress", "elastic_tangent", "sliding_stress", "sliding_tangent",
             "numpy_stress", "elastic_floor", "sliding_floor", "elastic_floor_ratio",
             "sliding_floor_ratio", "doubles_per_meso", "bytes_per_point", "threads",
             "threads_speedup")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=_positive, default=256,
                    help="quadrature points per update call")
    ap.add_argument("--repeat", type=_positive, default=7,
                    help="timed repetitions (median kept)")
    ap.add_argument("--numpy-points", type=_positive, default=8,
                    help="points for the NumPy version")
    ap.add_argument("--json", action="store_true", help="print only the final JSON line")
    ap.add_argument("--no-threads", action="store_true",
                    help="skip the thread-parallel loop (threads_speedup null)")
    add_arguments(ap)
    args = ap.parse_args(argv)
    say = (lambda *a, **k: None) if args.json else print
    par = from_args(args)
    mat = H3DMaterial(par, event_mode=True, n_substeps=1)
    k, n = mat.orientations.size, args.points
    nbytes = 8 * mat.state_size
    layout = str(getattr(mat, "state_layout", "?"))
    say(f"orientation set {par.orientations!r} -> {mat.orientations.name!r}: {k} meso-structures"
        f" per point, {n} points per call, 1 sub-step, median of {args.repeat}")
    say(f"state layout {layout.split(':')[0]!r}: {mat.state_size} doubles = "
        f"{nbytes / 1024:.1f} KiB per point and buffer ({mat.state_size / k:.3f} doubles per "
        f"meso-structure, the per-point part included)")
    result = {}
    states = make_states(mat)
    for label, s, de in states:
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
        n_div, n_sqrt = FLOOR_COUNTS[label]
        floor = time_floor(label, max(1, act * n), args.repeat)
        result[f"{label}_floor"] = floor
        result[f"{label}_floor_ratio"] = floor / result[f"{label}_stress"]
        say(f"  floor         : {floor:7.2f} M lanes/s/core ({n_div} divisions and {n_sqrt} "
            f"square roots per lane, {max(1, act * n)} lanes); stress-only update / floor: "
            f"{result[f'{label}_floor_ratio']:.2f}")
        if label == "elastic":
            if has_numpy_layout(mat):
                rate = time_numpy(mat, s, de, args.numpy_points, max(1, args.repeat // 2))
                say(f"  numpy stress  : {rate:7.2f} M active updates/s/core")
            else:
                rate = None
                say(f"  numpy stress  : skipped (the reference reads the layouts {NUMPY_LAYOUTS} "
                    "only)")
            result["numpy_stress"] = rate
        if label == "sliding" and mat.renews:
            rate = time_renewal(mat, s, de, n, args.repeat)
            result["renewal"] = rate
            say(f"  renewal       : {rate:7.2f} M active meso-structures renewed/s/core (once "
                f"per step, after the events)")
    result["threads"] = numba.get_num_threads()
    if args.no_threads:
        result["threads_speedup"] = None
        say("\n[threads] skipped (--no-threads)")
    else:
        # the same batch, wall time, serial against NUMBA_NUM_THREADS threads
        s, de = states[1][1:]
        threaded = H3DMaterial(par, event_mode=True, n_substeps=1, threads=True)
        walls = [time_kernel(m, s, de, n, args.repeat, True)[1] for m in (mat, threaded)]
        result["threads_speedup"] = walls[1] / walls[0]
        say(f"\n[threads] sliding state with the tangent, {n} points: {walls[0]:.2f} M/s wall "
            f"on 1 thread, {walls[1]:.2f} on {result['threads']}: "
            f"{result['threads_speedup']:.2f}x")
    result.update(doubles_per_meso=mat.state_size / k, bytes_per_point=nbytes)
    out = {key: round(v, 3) if isinstance(v, float) else v for key, v in result.items()}
    print(json.dumps({key: out[key] for key in JSON_KEYS}
                     | ({"renewal": out["renewal"]} if "renewal" in out else {})))
    sys.stdout.flush()


if __name__ == "__main__":
    main()
