"""The calibration fits the two parameters of the volumetric mechanism."""

import math
from pathlib import Path

import numpy as np
import pytest

from h3d_fenicsx.law.parameters import H3DParameters
from h3d_fenicsx.point import calibrate as cal
from h3d_fenicsx.point.driver import DriverOptions
from h3d_fenicsx.point.laboratory import make_h3d_material, oedometric_compression

KFS = H3DParameters.from_toml(Path(__file__).resolve().parent.parent / "h3d_fenicsx" / "data"
                              / "karlsruhe-fine-sand.toml")


def test_volumetric_parameters_are_fitted_only_with_the_mechanism():
    fit = cal.make_fit_parameters(["rearrangement_strain", "critical_state_slope"], {}, KFS)
    assert [f.name for f in fit] == ["rearrangement_strain", "critical_state_slope"]
    assert fit[0].log and not fit[1].log  # lambda_r may be 0: a linear variable
    assert (fit[0].lower, fit[0].upper) == (0.5, 30.0)
    assert (fit[1].lower, fit[1].upper) == (0.0, 0.05)
    # the unit variable maps back onto the value (log scale for gamma_v)
    assert math.isclose(fit[0].from_unit(fit[0].to_unit(3.458)), 3.458, rel_tol=1e-12)
    off = KFS.with_overrides(volumetric="none")
    for name in ("rearrangement_strain", "critical_state_slope"):
        with pytest.raises(cal.CalibrationError, match=f"{name}: it acts only with the "
                                                         "volumetric mechanism"):
            cal.make_fit_parameters([name], {}, off)
    with pytest.raises(cal.CalibrationError, match="outside the validated range"):
        cal.make_fit_parameters(["critical_state_slope"], {"critical_state_slope": (0.0, 0.5)},
                                KFS)


def _de_oedometric(params, eps=4e-3, d_eps=2e-4):
    """Fall of e over an oedometric compression to ``eps`` from the stress-free state."""
    m = make_h3d_material(params.with_overrides(orientations="axisym:8x8+sym", e0=0.85))
    r = oedometric_compression(m, None, eps, d_eps, options=DriverOptions(axisymmetric=True))
    return float(r.stress[-1, 0]), float(r.e[0] - r.e[-1])


def test_a_fitted_rearrangement_strain_reaches_the_law():
    # apply_values sets gamma_v: the longer a chain survives compression (larger gamma_v),
    # the less it rearranges, so the same oedometric strain needs a higher vertical stress
    soft = cal.apply_values(KFS, ["rearrangement_strain"], [1.0])
    stiff = cal.apply_values(KFS, ["rearrangement_strain"], [30.0])
    assert soft.rearrangement_strain == 1.0 and stiff.rearrangement_strain == 30.0
    s_soft, de_soft = _de_oedometric(soft)
    s_stiff, de_stiff = _de_oedometric(stiff)
    assert math.isclose(de_soft, de_stiff, rel_tol=1e-9)  # same strain path
    assert s_stiff > 1.5 * s_soft, (s_soft, s_stiff)
    assert np.isfinite([s_soft, s_stiff]).all()


def test_fitted_toml_keeps_the_volumetric_mechanism(tmp_path):
    # a file fitted from a start with the mechanism must still have it (it was dropped)
    import tomllib

    fit = cal.make_fit_parameters(["rearrangement_strain"], {}, KFS)
    fitted = KFS.with_overrides(rearrangement_strain=5.25, critical_state_slope=0.011)
    res = cal.CalibrationResult(
        tests=[], targets=[], fit=fit, base=KFS, fitted=fitted, values=np.array([5.25]),
        start_objective=1.0, objective=0.5, std_errors=np.ones(1), std_errors_stat=np.ones(1),
        roughness=0.0, s2=0.0, identifiable=["ok"], runs=[], curves=[], errors=[],
        start_errors=[], history=[], settings=cal.FitSettings(), options=cal.ObjectiveOptions(),
        timings={}, message="", n_evaluations=0)
    path = cal.write_fitted_toml(res, tmp_path / "fitted.toml")
    data = tomllib.loads(path.read_text())
    assert data["volumetric"] == "rearrangement" and data["rearrangement_strain"] == 5.25
    assert data["critical_state_slope"] == 0.011
    assert H3DParameters.from_toml(path) == fitted
