"""Mechanism off = the package: the prototype kernel against ``H3DMaterial``.

The shipped ``karlsruhe-fine-sand.toml`` (``turnover``) on ``axisym:16x16+sym`` (or
``--set``), one point, the same strain path applied to both, step by step, with the
package's event loop (commit + a zero-increment update until no event is pending, then
the renewal, a zero-increment update, commit again): isotropic compression (a = b), then
a triaxial-like path (b = -0.35 a, then b = -0.6 a: contraction then dilation, with
buckling), then an oedometric load/unload (b = 0). Prints the largest difference of
the stresses relative to the largest stress, of the void ratio and of the buckled
fraction; exits 1 if the stresses differ by more than 1e-9.

    PYTHONPATH=. NUMBA_CACHE_DIR=.numba-cache nice -n 15 python3 \
        prototypes/volumetric/check_off.py
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import kernel_vol as kv  # noqa: E402
from point_vol import PARAMS_FILE, Law, Point  # noqa: E402

from h3d_fenicsx.law.h3d import H3DMaterial  # noqa: E402
from h3d_fenicsx.law.parameters import H3DParameters  # noqa: E402


def path():
    steps = [(2e-5, 2e-5)] * 40
    steps += [(1e-3, -0.35e-3)] * 60 + [(1e-3, -0.6e-3)] * 120
    steps += [(2e-4, 0.0)] * 30 + [(-1e-4, 0.0)] * 30
    return steps


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--set", default="axisym:16x16+sym")
    ap.add_argument("--e0", type=float, default=0.85)
    args = ap.parse_args(argv)
    prm = dataclasses.replace(H3DParameters.from_toml(PARAMS_FILE), orientations=args.set)
    mat = H3DMaterial(prm)
    s0 = mat.initial_state(1, e0=np.array([args.e0]))
    s1 = np.empty_like(s0)
    stress = np.empty((1, 6))
    law = Law.shipped(orientations=args.set).build()
    pt = Point(law, args.e0)

    def pkg(a, b):
        nonlocal s0, s1
        deps = -np.array([[a, b, b, 0.0, 0.0, 0.0]])
        mat.update(deps, s0, stress, None, s1)
        s0, s1 = s1, s0
        return -stress[0, 0], -stress[0, 1]

    def proto(a, b):
        sa, sr, _ = pt.trial(a, b)
        pt.accept(sa, sr)
        return sa, sr

    worst = dict(stress=0.0, e=0.0, buckled=0.0)
    smax = 0.0
    nev = 0
    for a, b in path():
        x = pkg(a, b)
        y = proto(a, b)
        while mat.pending_events(s0)[0] > 0:
            nev += mat.commit_events(s0)
            kv.commit(pt.slots)
            x, y = pkg(0.0, 0.0), proto(0.0, 0.0)
        if mat.commit_renewal(s0):
            assert pt.renew()
            x, y = pkg(0.0, 0.0), proto(0.0, 0.0)
            while mat.pending_events(s0)[0] > 0:
                nev += mat.commit_events(s0)
                kv.commit(pt.slots)
                x, y = pkg(0.0, 0.0), proto(0.0, 0.0)
        else:
            pt.renew()
        smax = max(smax, abs(x[0]), abs(x[1]))
        worst["stress"] = max(worst["stress"], abs(x[0] - y[0]), abs(x[1] - y[1]))
        q = mat.quantities(s0)
        worst["e"] = max(worst["e"], abs(q["void_ratio"][0] - pt.e))
        worst["buckled"] = max(worst["buckled"], abs(q["buckled_fraction"][0] - pt.buckled()))
    rel = worst["stress"] / smax
    print(f"{args.set}: {len(path())} steps, {nev} buckling events, largest stress "
          f"{smax / 1e3:.1f} kPa; max |stress difference| / max stress = {rel:.2e}, "
          f"|e difference| {worst['e']:.1e}, |buckled fraction difference| "
          f"{worst['buckled']:.1e}")
    return 0 if rel < 1e-9 else 1


if __name__ == "__main__":
    sys.exit(main())
