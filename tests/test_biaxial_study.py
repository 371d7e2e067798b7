"""demos/biaxial_d_study.py's comparison of the two finest meshes ."""

import importlib.util
import json

import numpy as np
import pytest
from conftest import REPO


@pytest.fixture(scope="module")
def study():
    spec = importlib.util.spec_from_file_location("biaxial_d_study",
                                                  REPO / "demos" / "biaxial_d_study.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _write_run(folder, u, force, width):
    folder.mkdir(parents=True)
    data = np.column_stack([u, force, u / 100, force / 0.05])
    np.savetxt(folder / "force_displacement.csv", data, delimiter=",", comments="",
               header="top_displacement_mm,force_N_per_m,eps_a,q_Pa")
    (folder / "band.json").write_text(json.dumps({"band_width_mm": width, "band_found": True}))


def test_finest_agreement_compares_up_to_twice_the_peak_displacement(tmp_path, study):
    # fine: a peak of 60 kN/m at 2.5 mm, so the comparison runs to 5 mm; coarse: the same
    # curve 2 % higher up to JUMP and 10 % higher beyond
    u = np.linspace(0.0, 8.0, 33)
    fine = 60e3 * np.minimum(u / 2.5, 1.0) - 2e3 * np.maximum(u - 2.5, 0.0)
    for jump, expected in [(4.0, 0.10), (5.5, 0.02)]:
        folder = tmp_path / f"jump{jump}"
        _write_run(folder / "nx20_D3.5", u, fine * np.where(u <= jump, 1.02, 1.10), 11.0)
        _write_run(folder / "nx40_D3.5", u, fine, 10.0)
        a = study.finest_agreement(folder, 20, 40, 3.5)
        assert a["h_mm"] == [2.5, 1.25] and a["compared_up_to_mm"] == 5.0
        assert a["max_force_difference"] == pytest.approx(expected, rel=1e-12)
        assert a["force_difference_at_2x_peak_disp"] == pytest.approx(expected, rel=1e-12)
        assert a["width_difference"] == pytest.approx(0.1, rel=1e-12)
