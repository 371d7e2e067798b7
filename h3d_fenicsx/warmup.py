"""Compile (and cache) every Numba kernel of the package once.

Run at image build time (``python -m h3d_fenicsx.warmup``) so that runs and
test sessions load the compiled kernels from ``NUMBA_CACHE_DIR`` instead of
compiling them on every rank at every start.
"""

import time

import numpy as np


def _exercise(material, n=2) -> None:
    deps = np.full((n, 6), -1e-5)
    state0 = material.initial_state(n)
    state1 = np.empty_like(state0)
    stress = np.empty((n, 6))
    tangent = np.empty((n, 6, 6))
    material.update(deps, state0, stress, tangent, state1)
    material.update(deps, state0, stress, None, state1)
    material.quantities(state1)
    material.pending_events(state1)
    material.commit_events(state1)
    material.stress_of(state1)
    if material.renews:
        state1[:, 1:7] += deps  # a drive for the renewal
        material.commit_renewal(state1)


def main() -> None:
    from h3d_fenicsx.law.elastic import LinearElastic
    from h3d_fenicsx.law.h3d import H3DMaterial
    from h3d_fenicsx.law.parameters import default_parameters

    t0 = time.perf_counter()
    _exercise(LinearElastic(1e7, 0.3))
    params = default_parameters()
    _exercise(H3DMaterial(params))  # the vectorised kernel (normal projection, 1 sub-step)
    _exercise(H3DMaterial(params, threads=True))  # its thread-parallel compilation
    literal = params.with_overrides(localisation="literal", orientations="product:2x2x2")
    _exercise(H3DMaterial(literal))  # the scalar kernel
    _exercise(H3DMaterial(literal, threads=True))
    turnover = params.with_overrides(renewal="turnover", orientations="product:2x2x2")
    _exercise(H3DMaterial(turnover))  # the renewal turnover
    print(f"numba kernels compiled in {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
