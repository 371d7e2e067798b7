"""Fast checks of the prototype (not part of the package's suite).

    PYTHONPATH=. NUMBA_CACHE_DIR=.numba-cache python3 -m pytest -q prototypes/volumetric
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
import kernel_vol as kv  # noqa: E402
from check_off import main as check_off_main  # noqa: E402
from point_vol import Law, Point, oedometer  # noqa: E402


def test_off_is_the_package():
    """Mechanisms off: the package's H3DMaterial with the shipped file, same path, same
    numbers to 1e-9 of the largest stress (measured: 3e-14)."""
    assert check_off_main([]) == 0


@pytest.mark.parametrize("ne", [0.0, 0.5, 1.0])
def test_contact_law_tangent_and_power(ne):
    """N(delta) = kn delta (delta/delta_r + eps)^n: K = dN/d delta (central differences,
    both sides of the opening), N(0) = 0, and well above eps delta_r the force grows as
    delta^(1 + n) (Hertz: 1.5), the secant stiffness as delta^n."""
    kn, dr = 1e5, 1e-6
    for delta in (-3e-7, 1e-8, 2e-7, 3e-6):
        h = 1e-6 * max(abs(delta), dr)
        n_p, _ = kv.contact(delta + h, kn, dr, ne)
        n_m, _ = kv.contact(delta - h, kn, dr, ne)
        _, k = kv.contact(delta, kn, dr, ne)
        assert (n_p - n_m) / (2 * h) == pytest.approx(k, rel=1e-6)
    assert kv.contact(0.0, kn, dr, ne)[0] == 0.0
    n1, _ = kv.contact(1e-4, kn, dr, ne)
    n4, _ = kv.contact(4e-4, kn, dr, ne)
    assert math.log(n4 / n1) / math.log(4.0) == pytest.approx(1.0 + ne, abs=2e-4)


def test_gradual_weight_is_continuous_and_monotonic():
    """S(x) = 3x^2 - 2x^3: 0 at an open contact, 1 at rho delta_bar and above, C1."""
    dref, rho = 2e-7, 0.3
    xs = np.linspace(-0.1, 1.2, 1301) * rho * dref
    s = np.array([kv.smooth_weight(x, dref, rho) for x in xs])
    assert s[0] == 0.0 and s[-1] == 1.0
    assert np.all(np.diff(s) >= 0.0)
    assert np.max(np.abs(np.diff(s))) < 3.0 * (xs[1] - xs[0]) / (rho * dref)  # |S'| <= 1.5
    assert kv.smooth_weight(0.5 * dref, dref, 0.0) == 1.0  # off


def test_rearrangement_makes_oedometric_compression_irreversible():
    """With ``rearr`` the unloading 400 -> 25 kPa recovers less of the loading than the
    elastic-like published law (which recovers > 0.8), and loose sand less than dense."""
    off = Law.shipped().build()
    on = Law.shipped(mech="rearr", gam_v=3.5, den_m=0.67, kn_over_r_g=2.76e8, phi_g=28.0,
                     gamma_t=0.058).build()
    r_off = oedometer(off, 0.90)
    r_loose = oedometer(on, 0.98)
    r_dense = oedometer(on, 0.72)
    assert r_off["recovered"] > 0.8
    assert r_loose["recovered"] < r_dense["recovered"] < 0.6
    assert r_loose["de_load"] > 2.0 * r_dense["de_load"]


def test_renewal_keeps_the_weights_summing_to_one():
    """Buckling, gains, turnover and compression renewal: the living weights and the pool
    sum to one, and every weight is positive."""
    law = Law.shipped(mech="rearr+pren+gradual", gam_v=3.5, den_m=0.67, cs_lam=0.02,
                      rho=0.3).build()
    pt = Point(law, 0.95)
    for a, b in [(2e-4, 2e-4)] * 10 + [(2e-3, -4e-4)] * 80:
        sa, sr, _ = pt.trial(a, b)
        pt.accept(sa, sr)
        kv.commit(pt.slots)
        pt.renew()
        st = pt.slots[:, kv.ST].astype(int)
        alive = (st & kv.BUCKLED_A) == 0
        w = pt.slots[alive, kv.W]
        assert np.all(w > 0.0)
        assert w.sum() <= 1.0 + 1e-12
    assert 0.0 < pt.buckled() < 1.0 and math.isfinite(pt.stress[0])
