"""Benchmark of the 3D-H kernel (not a test): prints throughput, memory and the targets.

One *meso-structure update* is one sub-step of one meso-structure (both hexagons,
localisation, contact law, meso-stress and averaging); the runs below use one sub-step
per update. Per-core rates use the process CPU time (the Numba kernel is serial), so
they are not inflated or deflated by other jobs sharing the cores; wall-clock rates are
printed beside them.

Two states, each reached at one material point and copied to every point:
  * isotropic: isotropic compression to 200 kPa (all contacts elastic);
  * shear: then drained triaxial compression along x1 (lateral stress held at 200 kPa,
    axial strain steps of 1e-4, events committed) to 3 % axial strain, where part of
    the meso-structures slide and part are buckled.
The increment of the timed update continues each state's path.

Usage: python demos/benchmark_kernel.py [--points N] [--orientations NAME] [--repeat R]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from h3d_fenicsx.law import kernel as K
from h3d_fenicsx.law.h3d import H3DMaterial
from h3d_fenicsx.law.kernel_numpy import numpy_update
from h3d_fenicsx.law.orientations import orientation_set
from h3d_fenicsx.law.parameters import add_arguments, from_args

TARGETS = {"stress": 12e6, "tangent": 6e6, "speedup": 5.0, "doubles": 14}
ISO = np.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0])


def _step(mat, s, de, tangent=False):
    n = s.shape[0]
    st, s1 = np.zeros((n, 6)), np.empty_like(s)
    tg = np.zeros((n, 6, 6)) if tangent else None
    mat.update(np.ascontiguousarray(np.broadcast_to(de, (n, 6))), s, st, tg, s1)
    return st, tg, s1


def make_states(mat, p0=200e3, ea_shear=0.03):
    """(isotropic state, its increment), (shear state, its increment) for one point."""
    s = mat.initial_state(1)
    while True:
        st, _, s1 = _step(mat, s, -1e-5 * ISO)
        if -st[0, :3].mean() > p0:
            break
        s = s1
    x = -1e-5
    for _ in range(30):
        st, tg, s1 = _step(mat, s, x * ISO, tangent=True)
        r = -st[0, :3].mean() - p0
        if abs(r) < 1e-10 * p0:
            break
        x += 3.0 * r / tg[0, :3, :3].sum()
    iso = s1
    # drained triaxial compression (lateral stress held at p0 by Newton on the lateral
    # strain, events committed and re-equilibrated at the same axial strain)
    s, el = iso, 0.0
    dea = -1e-4

    def lateral(s, dea, el):
        for _ in range(50):
            st, tg, s1 = _step(mat, s, np.array([dea, el, el, 0.0, 0.0, 0.0]), tangent=True)
            r = st[0, 1] + p0
            if abs(r) < 1e-8 * p0:
                break
            el -= r / (tg[0, 1, 1] + tg[0, 1, 2])
        return s1, el

    for _ in range(int(round(ea_shear / -dea))):
        s, el = lateral(s, dea, el)
        for _ in range(20):
            if not mat.commit_events(s):
                break
            s, _ = lateral(s, 0.0, 0.0)
    return [("isotropic", iso, -1e-6 * ISO), ("shear", s, np.array([dea, el, el, 0, 0, 0.0]))]


def _time(fun, repeat):
    best_cpu = best_wall = np.inf
    for _ in range(repeat):
        c0, w0 = time.process_time(), time.perf_counter()
        fun()
        best_cpu = min(best_cpu, time.process_time() - c0)
        best_wall = min(best_wall, time.perf_counter() - w0)
    return best_cpu, best_wall


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=256, help="quadrature points per update call")
    ap.add_argument("--repeat", type=int, default=5, help="timed repetitions (best is kept)")
    ap.add_argument("--numpy-points", type=int, default=16, help="points for the NumPy version")
    add_arguments(ap)
    args = ap.parse_args(argv)
    par = from_args(args)
    oset = orientation_set(par.orientations)
    mat = H3DMaterial(par, oset, event_mode=True, n_substeps=1)
    k = oset.size
    n = args.points
    print(f"orientation set {par.orientations!r} -> {oset.name!r}: {k} meso-structures per point"
          f" (symmetry group {oset.group_size}), {n} points per call, 1 sub-step")
    print(f"state: {K.NF} doubles per meso-structure + {K.NX} per point = "
          f"{mat.state_size} doubles = {8 * mat.state_size / 1024:.1f} KiB per point "
          f"(state0 + state1: {16 * mat.state_size / 1024:.1f} KiB)")
    states = make_states(mat)
    rot, w = oset.mandel_rotations(), oset.weights
    nargs = (rot, w, par.kn, par.kt, par.tan_phi_g, 2 * par.r_g, par.meso_volume0)
    rates = {"stress": [], "tangent": [], "numpy": []}
    for label, s1, de in states:
        q = mat.quantities(s1)
        print(f"\n[{label}] p = {-mat.stress_of(s1)[0, :3].mean() / 1e3:.1f} kPa, "
              f"q = {(mat.stress_of(s1)[0, 1] - mat.stress_of(s1)[0, 0]) / 1e3:.1f} kPa, "
              f"sliding {q['sliding_fraction'][0]:.3f}, buckled {q['buckled_fraction'][0]:.3f}")
        live = 1.0 - float(np.mean(mat.meso_state(s1)["buckled_a"]
                                   & mat.meso_state(s1)["buckled_b"]))
        s0 = np.ascontiguousarray(np.repeat(s1, n, axis=0))
        dep = np.ascontiguousarray(np.tile(de, (n, 1)))
        out, stress, tangent = np.empty_like(s0), np.zeros((n, 6)), np.zeros((n, 6, 6))
        mat.update(dep, s0, stress, tangent, out)  # compile / warm up
        for mode, tg in (("stress", None), ("tangent", tangent)):
            cpu, wall = _time(lambda tg=tg, dep=dep, s0=s0, stress=stress, out=out:
                              mat.update(dep, s0, stress, tg, out), args.repeat)
            rate = n * k / cpu
            rates[mode].append(rate)
            print(f"  numba {mode:8s}: {rate / 1e6:7.2f} M meso-updates/s/core "
                  f"({n * k / wall / 1e6:.2f} wall; {n * k * live / cpu / 1e6:.2f} M non-buckled"
                  f"), {n / cpu:9.0f} points/s/core")
        npn = max(1, args.numpy_points)
        numpy_update(de, s1[0], *nargs)

        def run_numpy(npn=npn, de=de, s1=s1):
            for _ in range(npn):
                numpy_update(de, s1[0], *nargs)

        cpu, wall = _time(run_numpy, max(1, args.repeat // 2))
        rate = npn * k / cpu
        rates["numpy"].append(rate)
        print(f"  numpy stress  : {rate / 1e6:7.2f} M meso-updates/s/core "
              f"({npn * k / wall / 1e6:.2f} wall), {npn / cpu:9.0f} points/s/core")
    mean = {m: float(np.mean(v)) for m, v in rates.items()}
    speedup = mean["stress"] / mean["numpy"]
    print("\nmean of the two states:")
    print(f"  stress only : {mean['stress'] / 1e6:.2f} M/s/core, "
          f"{mean['stress'] / k:.0f} points/s/core "
          f"(target >= {TARGETS['stress'] / 1e6:.0f} M): "
          f"{'met' if mean['stress'] >= TARGETS['stress'] else 'NOT met'}")
    print(f"  with tangent: {mean['tangent'] / 1e6:.2f} M/s/core, "
          f"{mean['tangent'] / k:.0f} points/s/core "
          f"(target >= {TARGETS['tangent'] / 1e6:.0f} M): "
          f"{'met' if mean['tangent'] >= TARGETS['tangent'] else 'NOT met'}")
    print(f"  numba / numpy (stress): {speedup:.1f}x (target >= {TARGETS['speedup']:g}x): "
          f"{'met' if speedup >= TARGETS['speedup'] else 'NOT met'}")
    print(f"  doubles per meso-structure: {K.NF} (target <= {TARGETS['doubles']}): "
          f"{'met' if K.NF <= TARGETS['doubles'] else 'NOT met'}")


if __name__ == "__main__":
    main()
