"""How the oedometric start from the stress-free state depends on its resolution.

Run it (host Python with NumPy, Numba; about 1 min)::

    python demos/volumetric_start_resolution.py [--params FILE] [--e0 0.70]

One material point (``axisym:16x16+sym``, axisymmetric path) from the stress-free state at
``--e0``, compressed oedometrically (lateral strains zero) to 400 kPa, three ways:

* strain controlled (:func:`h3d_fenicsx.point.laboratory.oedometric_compression`), axial
  increments 1e-4, 1e-5, 2e-6;
* stress controlled (:func:`h3d_fenicsx.point.oedometer.oedometric_sigma_v`, as the
  calibration runs the oedometer): a K0 start to 25 kPa in ``n_start`` = 20, 100, 400
  equal stress increments, then steps of at most ``d_ln_sigma`` in ln sigma_v;

each with the file's ``critical_state_slope`` and with 0. A rate-independent law gives the
same e(sigma_v) every way once the steps are fine. Printed: e at 25 and 400 kPa per run.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from h3d_fenicsx.law.parameters import H3DParameters  # noqa: E402
from h3d_fenicsx.point.driver import DriverOptions  # noqa: E402
from h3d_fenicsx.point.laboratory import make_h3d_material, oedometric_compression  # noqa: E402
from h3d_fenicsx.point.oedometer import oedometric_sigma_v  # noqa: E402

SHIPPED = REPO / "h3d_fenicsx" / "data" / "karlsruhe-fine-sand.toml"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--params", type=Path, default=SHIPPED, help="parameter file (TOML)")
    ap.add_argument("--e0", type=float, default=0.70, help="stress-free void ratio")
    args = ap.parse_args(argv)
    try:
        base = H3DParameters.from_toml(args.params).with_overrides(
            orientations="axisym:16x16+sym", e0=args.e0)
    except (OSError, ValueError) as exc:
        print(f"error: {str(exc).splitlines()[0]}")
        return 2
    opt = DriverOptions(axisymmetric=True)
    for lam in (base.critical_state_slope, 0.0):
        params = base.with_overrides(critical_state_slope=lam)
        print(f"critical_state_slope = {lam:g}")
        for d in (1e-4, 1e-5, 2e-6):
            r = oedometric_compression(make_h3d_material(params), None, 0.012, d, options=opt)
            sv, e = r.stress[:, 0], r.e
            print(f"  strain controlled, d_eps {d:g}: e(25 kPa) {np.interp(25e3, sv, e):.5f}, "
                  f"e(400 kPa) {np.interp(400e3, sv, e):.5f}", flush=True)
        for n, dln in ((20, 0.05), (100, 0.01), (400, 0.01)):
            try:
                o = oedometric_sigma_v(make_h3d_material(params), (400e3,), n_start=n,
                                       d_ln_sigma=dln, options=opt)
            except Exception as exc:  # a start that does not converge is a result here
                print(f"  stress controlled, n_start {n}: failed ({str(exc)[:80]})")
                continue
            e25 = o.e[o.branch == 0][-1]
            print(f"  stress controlled, n_start {n}, d_ln_sigma {dln:g}: e(25 kPa) {e25:.5f}, "
                  f"e(400 kPa) {o.e[-1]:.5f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
