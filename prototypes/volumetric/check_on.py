"""Mechanism on = the package: the prototype kernel with ``rearr+pren+gradual`` against
``H3DMaterial`` with ``volumetric = "rearrangement"`` and the shipped
``karlsruhe-fine-sand.toml``, on the path of ``check_off.py`` (the same event loop; the
prototype's pren reference set to the package's closed form, 100 kPa / (kn / r_g)).
The package freezes the pren shift below a quarter of that force level (its
``FORCE_FLOOR``), the prototype does not: with the shipped critical_state_slope the two
differ by 1.2e-3 of the largest stress on this path, which starts from the unloaded
state; with ``--slope 0`` (default here) the comparison is exact. Prints the stresses
every 40 steps and the largest difference over the largest stress (measured 1.4e-13
with ``axisym:16x16+sym`` and slope 0); exits 1 above 1e-9 with slope 0.

    PYTHONPATH=. NUMBA_CACHE_DIR=.numba-cache python3 prototypes/volumetric/check_on.py
"""
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import check_off as co
import kernel_vol as kv
from point_vol import Law, Point

from h3d_fenicsx.law.h3d import H3DMaterial
from h3d_fenicsx.law.parameters import H3DParameters

SET = "axisym:16x16+sym"
SLOPE = float(sys.argv[sys.argv.index("--slope") + 1]) if "--slope" in sys.argv else 0.0
E0 = 0.85


def main() -> int:
    prm = H3DParameters.from_toml("karlsruhe-fine-sand").with_overrides(
        orientations=SET, critical_state_slope=SLOPE)
    mat = H3DMaterial(prm)
    s0 = mat.initial_state(1, e0=np.array([E0]))
    s1 = np.empty_like(s0)
    stress = np.empty((1, 6))
    law = Law(kn_over_r_g=prm.kn / prm.r_g, kt_over_kn=prm.kt_over_kn, phi_g=prm.phi_g,
              gamma_t=prm.renewal_strain, chi=prm.renewal_load, mech="rearr+pren+gradual",
              gam_v=prm.rearrangement_strain, den_m=2 / 3, rho=0.3,
              cs_lam=prm.critical_state_slope, cs_ref=1e5 / (prm.kn / prm.r_g),
              orientations=SET, r_g=prm.r_g).build()
    pt = Point(law, E0)

    def pkg(a, b):
        nonlocal s0, s1
        mat.update(-np.array([[a, b, b, 0, 0, 0]]), s0, stress, None, s1)
        s0, s1 = s1, s0
        return -stress[0, 0], -stress[0, 1]

    def proto(a, b):
        sa, sr, _ = pt.trial(a, b)
        pt.accept(sa, sr)
        return sa, sr

    def events(x, y):
        while mat.pending_events(s0)[0] > 0:
            mat.commit_events(s0)
            kv.commit(pt.slots)
            x, y = pkg(0.0, 0.0), proto(0.0, 0.0)
        return x, y

    smax = worst = 0.0
    for i, (a, b) in enumerate(co.path(), start=1):
        x, y = events(pkg(a, b), proto(a, b))
        renewed = (mat.commit_renewal(s0), pt.renew())
        if any(renewed):
            x, y = events(pkg(0.0, 0.0), proto(0.0, 0.0))
        smax = max(smax, abs(x[0]), abs(x[1]))
        worst = max(worst, abs(x[0] - y[0]), abs(x[1] - y[1]))
        if i % 40 == 0:
            print(f"{i} package {x[0] / 1e3:.1f} {x[1] / 1e3:.1f} prototype {y[0] / 1e3:.1f} "
                  f"{y[1] / 1e3:.1f} kPa, e {mat.quantities(s0)['void_ratio'][0]:.5f} "
                  f"{pt.e:.5f}")
    print(f"max |stress difference| / max stress = {worst / smax:.2e}")
    return 0 if worst / smax < 1e-9 or SLOPE != 0.0 else 1


if __name__ == "__main__":
    sys.exit(main())
