"""What the volumetric mechanism costs (not a test): the kernel with ``rearrangement``
against ``turnover`` alone, per active meso-structure, on the same states.

The state of a law with the mechanism is that of ``turnover`` plus one double per point
(the mean overlap at the last renewal, the scale of gradual buckling), so both laws can
update the very same meso-structures: the states are made once, with the mechanism, and
the ``turnover`` material gets them without their last double. Three states of one
point, copied to every point of the batch:

* ``isotropic``: isotropic compression to 200 kPa (rearrangement has acted; no weight
  fades);
* ``loose``, ``dense``: drained compression at 200 kPa to 10 % from e0 0.95 and 0.75 (a
  share of the meso-structures fading, sliding contacts).

The timed increment is the last one of the path; each is timed stress-only and with the
tangent, and the renewal once per committed step on the sheared state (the drive of that
increment). The two laws alternate, ``--repeat`` times each; a figure is the smallest
process CPU time of its repetitions (the kernels are serial; the smallest is the least
disturbed by other jobs), and the ratio is mechanism over ``turnover``.

Usage: python demos/benchmark_volumetric.py [--points N] [--repeat R] [--json] [law options]
(default law: ``karlsruhe-fine-sand.toml``; it must have ``volumetric = "rearrangement"``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from h3d_fenicsx.cli import parameters_from_cli
from h3d_fenicsx.law.h3d import H3DMaterial
from h3d_fenicsx.law.orientations import orientation_set
from h3d_fenicsx.law.parameters import add_arguments
from h3d_fenicsx.point.driver import DriverOptions
from h3d_fenicsx.point.laboratory import isotropic_compression, isotropic_then_drained

P0 = 200e3
STATES = {"isotropic": None, "loose": 0.95, "dense": 0.75}


def _positive(text: str) -> int:
    n = int(text)
    if n < 1:
        raise argparse.ArgumentTypeError(f"{text} is not allowed: it must be an integer >= 1")
    return n


def _state_and_increment(params, e0):
    """One point's state and a step that continues its path (Mandel, tension +): an
    isotropic compression of 1e-4, or an axial one of 1e-3 with the lateral expansion
    of a dilating sand."""
    opts = DriverOptions(axisymmetric=orientation_set(params.orientations).axisymmetric)
    if e0 is None:
        res = isotropic_compression(H3DMaterial(params), P0, options=opts)
        return res.state, np.array([-1e-4, -1e-4, -1e-4, 0.0, 0.0, 0.0])
    res = isotropic_then_drained(H3DMaterial(params.with_overrides(e0=e0)), P0, 0.10, 1e-3,
                                 options=opts)
    return res.state, np.array([-1e-3, 3e-4, 3e-4, 0.0, 0.0, 0.0])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--points", type=_positive, default=64, help="points per batch")
    ap.add_argument("--repeat", type=_positive, default=7, help="repetitions per figure")
    ap.add_argument("--json", action="store_true", help="print only the final JSON line")
    add_arguments(ap)
    args = ap.parse_args(argv)
    if args.params is None:
        args.params = "karlsruhe-fine-sand.toml"
    try:
        vol = parameters_from_cli(args)
        if vol.volumetric != "rearrangement":
            raise ValueError(f"volumetric = {vol.volumetric!r} is not allowed here: this "
                             "benchmark needs 'rearrangement'")
    except ValueError as exc:
        print(f"benchmark_volumetric: {exc}", file=sys.stderr)
        return 2
    turn = vol.with_overrides(volumetric="none")
    m_vol, m_turn = H3DMaterial(vol), H3DMaterial(turn)
    k = m_vol.orientations.size
    n = args.points
    say = (lambda *a: None) if args.json else print
    result = {"orientations": m_vol.orientations.name, "points": n, "repeat": args.repeat}
    for name, e0 in STATES.items():
        one, de = _state_and_increment(vol, e0)
        s_vol = np.ascontiguousarray(np.repeat(one, n, axis=0))
        s_turn = np.ascontiguousarray(s_vol[:, :m_turn.state_size])
        active = (m_vol.meso_state(one)["buckled_a"][0] == 0).sum() * n
        deps = np.repeat(de[None, :], n, axis=0)
        for label, tangent in (("stress", None), ("tangent", np.zeros((n, 6, 6)))):
            runs = [(law, mat, s, np.zeros((n, 6)), np.empty_like(s)) for law, mat, s in
                    (("rearrangement", m_vol, s_vol), ("turnover", m_turn, s_turn))]
            times = {law: [] for law, *_ in runs}
            for _, mat, s, st, s1 in runs:
                mat.update(deps, s, st, tangent, s1)  # compile, warm the caches
            for _ in range(args.repeat):  # alternate the two laws
                for law, mat, s, st, s1 in runs:
                    t = time.process_time()
                    mat.update(deps, s, st, tangent, s1)
                    times[law].append(time.process_time() - t)
            ns = {law: 1e9 * min(v) / active for law, v in times.items()}
            ratio = ns["rearrangement"] / ns["turnover"]
            result[f"{name}_{label}_ns"] = {law: round(v, 1) for law, v in ns.items()}
            result[f"{name}_{label}_ratio"] = round(ratio, 3)
            say(f"{name:9s} {label:7s}: {ns['rearrangement']:7.1f} ns with the mechanism, "
                f"{ns['turnover']:7.1f} ns turnover alone per active meso-structure: "
                f"{ratio:.2f}x")
        if e0 is not None:  # the renewal of a committed step
            st = np.zeros((n, 6))
            base = {}
            for mat, s in ((m_vol, s_vol), (m_turn, s_turn)):
                s1 = np.empty_like(s)
                mat.update(deps, s, st, None, s1)
                mat.commit_events(s1)
                base[mat] = s1
            times = {"rearrangement": [], "turnover": []}
            for _ in range(args.repeat):
                for law, mat in (("rearrangement", m_vol), ("turnover", m_turn)):
                    c = base[mat].copy()
                    t = time.process_time()
                    mat.commit_renewal(c)
                    times[law].append(time.process_time() - t)
            ns = {law: 1e9 * min(v) / (k * n) for law, v in times.items()}
            ratio = ns["rearrangement"] / ns["turnover"]
            result[f"{name}_renewal_ns"] = {law: round(v, 1) for law, v in ns.items()}
            result[f"{name}_renewal_ratio"] = round(ratio, 3)
            say(f"{name:9s} renewal: {ns['rearrangement']:7.1f} ns with the mechanism, "
                f"{ns['turnover']:7.1f} ns turnover alone per meso-structure: {ratio:.2f}x")
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
