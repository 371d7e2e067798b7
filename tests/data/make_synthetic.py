"""Make the synthetic laboratory tests of ``tests/test_calibrate.py`` (run once, committed).

Drained triaxial tests computed by the package's own drivers with known parameters, at
three confining pressures, written in the ``kfs`` format of the Karlsruhe fine sand files
(``h3d_fenicsx.point.labdata``): two header lines, a blank line, CRLF, columns eps1 [%],
epsv [%], eps3 [%], epsq [%], void ratio, q [kPa], p [kPa], q/p.

How they are made (``python tests/data/make_synthetic.py``, about 10 s; ``--reference`` adds
the slow set made with the package's default orientation set, about 3 minutes):

* parameters: the shipped set with ``kn/r_g = TRUE["kn_over_r_g"]`` (at the shipped
  r_g), ``kt/kn = TRUE["kt_over_kn"]``, ``phi_g = TRUE["phi_g"]``, model e0 = 0.80;
* each test: isotropic compression to p0 = 100, 200, 400 kPa (20 steps), then drained
  triaxial compression at constant lateral stress to 15 % axial strain (engineering);
* fast set (``synthetic_p*.dat``): the calibration's test settings, orientation set
  ``FAST_SET`` with the axisymmetric fast path and axial increments ``FAST_D_EPS`` -- the
  same model the fit in the test runs, so that the round trip tests the calibration and
  not the discretisation; reference set (``reference_p*.dat``): ``default``
  (turned:40x40x40+sym), general path along x1, increments of 1e-4 (the issue's setting,
  used by the slow study in the test);
* readings: at unevenly spaced axial strains (gaps drawn uniformly in 0.03-0.08 %,
  like the laboratory files), the model's logarithmic strains converted to engineering
  strains (``1 - exp(-eps)``) and linearly interpolated;
* noise (seed ``SEED``): Gaussian, standard deviation 1 % of the test's peak q on q and
  1 % of the test's largest |eps_v| on eps_v; the first reading (the state at the start
  of shearing, which gives p0 and e0) is exact. p = sigma_r + q/3 with the model's
  lateral stress, e from eps_v.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent.parent))

from h3d_fenicsx.law.parameters import default_parameters  # noqa: E402
from h3d_fenicsx.point import driver, laboratory  # noqa: E402

TRUE = {"kn_over_r_g": 2.0e8, "kt_over_kn": 0.5, "phi_g": 32.0}
E0_MODEL = 0.80
PRESSURES_KPA = (100.0, 200.0, 400.0)
EPS_MAX = 0.15  # engineering axial strain of the last reading
FAST_SET = "axisym:32x32+sym"
FAST_D_EPS = 1e-3
SEED = 20240617


def true_parameters(orientations: str):
    base = default_parameters()
    return base.with_overrides(kn=TRUE["kn_over_r_g"] * base.r_g, kt_over_kn=TRUE["kt_over_kn"],
                               phi_g=TRUE["phi_g"], e0=E0_MODEL, orientations=orientations)


def model_run(p0: float, orientations: str, d_eps: float):
    axi = orientations.startswith("axisym")
    mat = laboratory.make_h3d_material(true_parameters(orientations))
    eps_log = d_eps * math.ceil(-math.log1p(-EPS_MAX) / d_eps - 1e-9)
    return laboratory.isotropic_then_drained(mat, p0, eps_log, d_eps,
                                             options=driver.DriverOptions(axisymmetric=axi))


def write_kfs(path: Path, res, p0: float, rng: np.random.Generator) -> None:
    ea_m = -np.expm1(-res.eps_a)  # engineering strains
    ev_m = -np.expm1(-res.eps_v)
    sig_r = res.p - res.q / 3.0
    gaps = rng.uniform(3e-4, 8e-4, size=int(EPS_MAX / 3e-4) + 10)
    x = np.concatenate([[0.0], np.cumsum(gaps)])
    x = x[x <= EPS_MAX]
    q = np.interp(x, ea_m, res.q)
    ev = np.interp(x, ea_m, ev_m)
    sr = np.interp(x, ea_m, sig_r)
    q_peak, ev_max = float(np.max(q)), float(np.max(np.abs(ev)))
    q[1:] += rng.normal(0.0, 0.01 * q_peak, size=len(x) - 1)
    ev[1:] += rng.normal(0.0, 0.01 * ev_max, size=len(x) - 1)
    p = sr + q / 3.0
    e_start = float(res.e[0])
    e = e_start - (1.0 + e_start) * ev
    eps3 = 0.5 * (ev - x)
    epsq = 2.0 / 3.0 * (x - eps3)
    lines = ["eps1        epsv      eps3             epsq       Void ratio    q           p"
             "          eta = q/p  ",
             "[%]         [%]       [%]              [%]        [-]           [kPa]       [kPa]"
             "      [-]", ""]
    for i in range(len(x)):
        lines.append("\t".join(f"{v:.9g}" for v in (100 * x[i], 100 * ev[i], 100 * eps3[i],
                                                     100 * epsq[i], e[i], q[i] / 1e3, p[i] / 1e3,
                                                     q[i] / p[i])))
    path.write_bytes(("\r\n".join(lines) + "\r\n").encode())
    print(f"wrote {path} ({len(x)} readings, p0 = {p0 / 1e3:g} kPa, e at the start of shearing "
          f"{e_start:.5f}, peak q {q_peak / 1e3:.1f} kPa)")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--reference", action="store_true",
                    help="also make reference_p*.dat with the default set and 1e-4 increments")
    args = ap.parse_args(argv)
    kinds = [("synthetic", FAST_SET, FAST_D_EPS)]
    if args.reference:
        kinds.append(("reference", "default", 1e-4))
    for prefix, oset, d_eps in kinds:
        rng = np.random.default_rng(SEED)
        for p0k in PRESSURES_KPA:
            res = model_run(1e3 * p0k, oset, d_eps)
            write_kfs(HERE / f"{prefix}_p{p0k:.0f}.dat", res, 1e3 * p0k, rng)
    return 0


if __name__ == "__main__":
    sys.exit(main())
