"""Whole drained triaxial curves against those of the unchanged kernel (commit d58a5cb).

``tests/regression/data/curves/`` holds the curves of ``tests/regression/make_curves.py``
(default set, e0 0.53 and 0.63; Karlsruhe set, e0 0.75 and 0.95; 50, 200 and 400 kPa;
to 25 % at d_eps_a = 1e-3) and the spread the unchanged kernel shows when its starting
state is nudged by 1e-15 relative (``spread.csv``). A curve of the current code passes
where its difference in peak q, in the median |dq| within +-2 % axial strain of the
peak and in eps_v (the largest over the curve) is within 3x that spread or within
0.5 % of the peak (0.1 % in eps_v, absolute), whichever is larger.

Like the point net this is a regression net, not a proof of correctness: it measures
against what d58a5cb computed. About 1 min on one core: marked ``slow``.
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import numpy as np
import pytest

REGRESSION = Path(__file__).resolve().parent / "regression"
sys.path.insert(0, str(REGRESSION))
import make_curves as mc  # noqa: E402

pytestmark = [pytest.mark.slow, pytest.mark.serial]
SPREAD_FACTOR, PEAK_SHARE, EPS_V_FLOOR = 3.0, 0.005, 1e-3


def _stored(name: str) -> np.ndarray:
    return np.loadtxt(mc.OUT / f"{name}.csv", delimiter=",", skiprows=1)


def _spread() -> dict[str, dict[str, float]]:
    with (mc.OUT / "spread.csv").open() as f:
        return {r["curve"]: {k: float(v) for k, v in r.items() if k != "curve"}
                for r in csv.DictReader(f)}


def curve_problems(name: str, ref: np.ndarray, new: np.ndarray, spread: dict) -> list[str]:
    """The criterion of the module doc; one message per quantity that fails."""
    if new.shape != ref.shape:
        return [f"{name}: {new.shape[0]} rows, stored {ref.shape[0]}"]
    d = mc.spread(ref, [new])
    peak = spread["peak_q"]
    out = []
    for key, floor in (("d_peak_q", PEAK_SHARE * peak), ("median_dq_peak", PEAK_SHARE * peak),
                       ("max_d_eps_v", EPS_V_FLOOR)):
        limit = max(SPREAD_FACTOR * spread[key], floor)
        if not d[key] <= limit:
            out.append(f"{name}: {key} = {d[key]:.4g} > {limit:.4g}")
    return out


def test_checker_catches_a_shifted_curve():
    """The criterion itself: q 0.6 % above the peak, or eps_v off by 0.15 %, fails;
    0.4 % of the peak and 0.05 % in eps_v pass."""
    name = "default_e0.53_p200"
    ref, spread = _stored(name), _spread()[name]
    peak = spread["peak_q"]
    for dq, dev, fails in ((0.006, 0.0, True), (0.0, 0.0015, True), (0.004, 0.0005, False)):
        new = ref.copy()
        new[:, 1] += dq * peak
        new[:, 3] += dev
        assert bool(curve_problems(name, ref, new, spread)) == fails


@pytest.mark.parametrize("case", mc.cases(), ids=[c[0] for c in mc.cases()])
def test_curve_against_d58a5cb(case):
    name, params, p0 = case
    mat = mc.make_h3d_material(params)
    iso = mc.isotropic_compression(mat, p0, mc.N_ISO, axis="x1")
    res = mc.drained_triaxial(mat, iso.state, mc.EPS_A_MAX, mc.D_EPS, "x1", confining=p0,
                              strain=iso.end_strain)
    problems = curve_problems(name, _stored(name), mc.curve(res), _spread()[name])
    assert not problems, "\n".join(problems)
