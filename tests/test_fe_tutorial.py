"""demos/tutorial_triaxial.py, the literate demo, run with short settings: its numbers.

The script is run in this process (``runpy``), on every rank of the run, so that it
cannot rot: with the elastic law its specimen must give the exact homogeneous answer,
with the 3D-H law the material-point driver's response step for step.
"""

import runpy
import sys

import numpy as np
import pytest
from conftest import REPO, assert_specimen_is_material_point, require

dolfinx = require("dolfinx")

from h3d_fenicsx.law.h3d import H3DMaterial  # noqa: E402
from h3d_fenicsx.law.parameters import default_parameters  # noqa: E402
from h3d_fenicsx.point import laboratory as drivers  # noqa: E402

SCRIPT = REPO / "demos" / "tutorial_triaxial.py"
MESH = REPO / "meshes" / "cylinder_n2.msh"
P0 = 200e3
ORIENTATIONS = "turned:12x12x12+sym"


def run_tutorial(monkeypatch, *args) -> dict:
    """Run the script with these options; return its globals (history, stepper, ...)."""
    monkeypatch.setattr(sys, "argv", [str(SCRIPT), "--mesh", str(MESH), "--p0", str(P0), *args])
    return runpy.run_path(str(SCRIPT), run_name="__main__")


def test_elastic_tutorial_is_exact(monkeypatch):
    E, NU = 30e6, 0.2
    ns = run_tutorial(monkeypatch, "--material", "elastic", "--young", str(E),
                      "--poisson", str(NU), "--step", "2.5e-3", "--final-strain", "0.01")
    h = ns["history"]
    ea = h["eps_a"][1:]
    np.testing.assert_allclose(ea, [2.5e-3, 5e-3, 7.5e-3, 1e-2], rtol=1e-14)
    # The homogeneous solution: q = E eps_a, eps_v = (1 - 2 nu) eps_a, p = p0 + q / 3.
    np.testing.assert_allclose(h["q"][1:], E * ea, rtol=1e-8)
    np.testing.assert_allclose(h["eps_v"][1:], (1 - 2 * NU) * ea, rtol=1e-8)
    np.testing.assert_allclose(h["p"], P0 + h["q"] / 3, rtol=1e-8)
    # The preloaded state is in equilibrium with p0: nothing moves, q = 0.
    assert abs(h["q"][0]) <= 1e-8 * P0 and h["eps_v"][0] == 0.0
    assert h["newton_iterations"][1] == 1  # a linear law, from zero: one iteration


@pytest.fixture(scope="module")
def material_point():
    material = H3DMaterial(default_parameters().with_overrides(orientations=ORIENTATIONS,
                                                              substeps=1))
    return drivers.isotropic_then_drained(material, P0, 0.02, 1e-3, axis="x3", n_iso=20)


def test_h3d_tutorial_is_the_material_point(monkeypatch, material_point):
    ns = run_tutorial(monkeypatch, "--orientations", ORIENTATIONS, "--step", "1e-3",
                      "--final-strain", "0.02")
    fe = ns["history"]
    assert len(fe["eps_a"]) == 21
    # q from the platen reaction, eps_v from div u, e from the law's per-point
    # quantity: each equals the driver's to 1e-6, with the same events per point.
    assert_specimen_is_material_point(fe, material_point, ns["n_points"], ns["stepper"])
    # Buckling events in the first steps and q well above p0: not a trivial comparison.
    assert material_point.events[1:].sum() > 0 and fe["q"].max() > 3 * P0


@pytest.mark.parametrize("args, named", [
    (["--step", "0"], "--step 0.0"),
    (["--p0", "-1"], "--p0 -1.0"),
    (["--material", "elastic", "--poisson", "0.5"], "0.5"),
    (["--orientations", "turned:0x4x4"], "turned:0x4x4"),
])
def test_tutorial_bad_input_exits_2(monkeypatch, capsys, args, named):
    with pytest.raises(SystemExit) as exit_info:
        run_tutorial(monkeypatch, *args)
    assert exit_info.value.code == 2
    assert named in capsys.readouterr().err.strip().splitlines()[-1]
