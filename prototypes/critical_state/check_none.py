"""Cross-check: the prototype with ``mech = "none"`` against the package's law and driver.

Same parameters (the published law's KFS fit), ``axisym:16x16+sym``, 200 kPa, e0 = 0.70
(the model's stress-free e0), 1e-3 axial increments, to 20 %. Prints q/p and e at a few
strains for both and writes nothing. The two drivers differ in their event loops (the
package's continuation against this prototype's re-equilibration at zero axial increment),
so a close, not bit-equal, agreement is expected.

    PYTHONPATH=. NUMBA_CACHE_DIR=/tmp/numba-cs nice -n 10 python3 \
        prototypes/critical_state/check_none.py
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from point import Law, drained_from_model_e0  # noqa: E402

from h3d_fenicsx.law.h3d import H3DMaterial  # noqa: E402
from h3d_fenicsx.law.parameters import H3DParameters  # noqa: E402
from h3d_fenicsx.point.driver import DriverOptions  # noqa: E402
from h3d_fenicsx.point.laboratory import isotropic_then_drained  # noqa: E402

E0, P0, DA, EMAX = 0.70, 200e3, 1e-3, 0.20
AT = (0.005, 0.01, 0.02, 0.05, 0.10, 0.15, 0.20)


def prototype():
    return drained_from_model_e0(Law(mech="none").build(), E0, P0, EMAX, DA)


def package():
    law = Law()
    r_g = 3.0e-4  # the package's length scale (only kn / r_g matters)
    prm = H3DParameters(kn=law.kn_over_r_g * r_g, kt_over_kn=law.kt_over_kn,
                        phi_g=law.phi_g, e0=E0, r_g=r_g, orientations="axisym:16x16+sym")
    res = isotropic_then_drained(H3DMaterial(prm), P0, EMAX, DA,
                                 options=DriverOptions(axisymmetric=True))
    return np.column_stack([res.eps_a, res.q_over_p, res.e])


def main():
    a = prototype()
    b = package()
    print(" eps_a   q/p proto  q/p package    e proto   e package")
    for x in AT:
        i = int(np.argmin(np.abs(a[:, 0] - x)))
        j = int(np.argmin(np.abs(b[:, 0] - x)))
        print(f"{x:6.3f}  {a[i, 1]:9.4f}  {b[j, 1]:11.4f}  {a[i, 2]:9.4f}  {b[j, 2]:10.4f}")
    assert math.isfinite(a[-1, 1])


if __name__ == "__main__":
    main()
