"""The module names of earlier versions: they warn, and give the very objects of the new ones.

For one release the flat names (``h3d_fenicsx.drivers``, ``h3d_fenicsx.kernel``, ...) and
``h3d_fenicsx.point.drivers`` (now :mod:`~h3d_fenicsx.point.driver`,
:mod:`~h3d_fenicsx.point.laboratory` and :mod:`~h3d_fenicsx.point.cli`) are plain modules
that emit a ``DeprecationWarning`` naming the new module and put the new module in their
place (the same module object: classes, ``isinstance`` checks and monkeypatches stay
one); ``python -m OLD_NAME`` still runs the command lines. Importing the package, its
sub-packages and the command-line helpers imports neither DOLFINx nor MPI (nor Numba
for the option checks), as the demos and the calibration's worker processes need.
"""

from __future__ import annotations

import importlib
import os
import subprocess
import sys
import warnings

import pytest
from conftest import REPO, require

#: Old name -> the module it now is (the law and point layers: no DOLFINx needed).
MOVED = {
    "h3d_fenicsx.material": "h3d_fenicsx.law.material",
    "h3d_fenicsx.elastic": "h3d_fenicsx.law.elastic",
    "h3d_fenicsx.parameters": "h3d_fenicsx.law.parameters",
    "h3d_fenicsx.orientations": "h3d_fenicsx.law.orientations",
    "h3d_fenicsx.kernel": "h3d_fenicsx.law.kernel",
    "h3d_fenicsx.kernel_numpy": "h3d_fenicsx.law.kernel_numpy",
    "h3d_fenicsx.h3d": "h3d_fenicsx.law.h3d",
    "h3d_fenicsx.calibrate": "h3d_fenicsx.point.calibrate",
}
#: The same for the finite element modules (DOLFINx needed).
MOVED_FEM = {
    "h3d_fenicsx.operator": "h3d_fenicsx.fem.operator",
    "h3d_fenicsx.solver": "h3d_fenicsx.fem.solver",
    "h3d_fenicsx.triaxial": "h3d_fenicsx.fem.triaxial",
    "h3d_fenicsx.mesh": "h3d_fenicsx.fem.mesh",
    "h3d_fenicsx.output": "h3d_fenicsx.fem.output",
}
#: The modules that share what ``h3d_fenicsx.point.drivers`` held.
SPLIT = ("h3d_fenicsx.point.driver", "h3d_fenicsx.point.controls",
         "h3d_fenicsx.point.laboratory", "h3d_fenicsx.point.cli", "h3d_fenicsx.cli")


def _import_fresh(name: str):
    """Import ``name`` as if for the first time (the shim runs again); its warnings."""
    parent, _, child = name.rpartition(".")
    sys.modules.pop(name, None)
    if child in vars(sys.modules[parent]):
        delattr(sys.modules[parent], child)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        __import__(name)  # no importlib frame: the warning points at this file
    return sys.modules[name], [w for w in caught if issubclass(w.category, DeprecationWarning)]


def _check_moved(old: str, new: str) -> None:
    target = importlib.import_module(new)
    module, caught = _import_fresh(old)
    assert module is target
    assert sys.modules[old] is target
    assert len(caught) == 1, [str(w.message) for w in caught]
    assert f"{old} is deprecated" in str(caught[0].message)
    assert new in str(caught[0].message)
    assert caught[0].filename == __file__  # points at the importer, not the shim


@pytest.mark.parametrize("old, new", MOVED.items(), ids=list(MOVED))
def test_old_name_warns_and_is_the_new_module(old, new):
    _check_moved(old, new)


@pytest.mark.fem
@pytest.mark.parametrize("old, new", MOVED_FEM.items(), ids=list(MOVED_FEM))
def test_old_fem_name_warns_and_is_the_new_module(old, new):
    require("dolfinx")
    _check_moved(old, new)


def test_point_drivers_gives_the_objects_of_the_split_modules():
    module, caught = _import_fresh("h3d_fenicsx.point.drivers")
    assert len(caught) == 1
    message = str(caught[0].message)
    assert "h3d_fenicsx.point.drivers is deprecated" in message
    for new in ("h3d_fenicsx.point.driver", "h3d_fenicsx.point.laboratory",
                "h3d_fenicsx.point.cli"):
        assert new in message
    homes = [importlib.import_module(m) for m in SPLIT]
    for name in module.__all__:
        found = [m for m in homes if name in getattr(m, "__all__", ())]
        assert found, f"{name} has no new home"
        assert getattr(module, name) is getattr(found[0], name), name
    # what the old module held, by name, all there
    for name in ("PointDriver", "DriverOptions", "PointResults", "DriverError",
                 "ConvergenceError", "isotropic_compression", "drained_triaxial",
                 "undrained_triaxial", "oedometric_compression", "mixed_path", "PathSegment",
                 "isotropic_then_drained", "make_h3d_material", "plot_results", "read_csv",
                 "drained_control", "undrained_control", "deviator_control", "build_parser",
                 "run_cli", "main", "parameters_from_cli", "check_writable_folder"):
        assert name in module.__all__


def test_flat_drivers_is_point_drivers_with_one_warning():
    point_drivers = importlib.import_module("h3d_fenicsx.point.drivers")
    module, caught = _import_fresh("h3d_fenicsx.drivers")
    assert module is point_drivers
    assert len(caught) == 1
    assert "h3d_fenicsx.drivers is deprecated" in str(caught[0].message)
    from h3d_fenicsx.point import driver

    assert module.PointDriver is driver.PointDriver


def _run(*args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO), env.get("PYTHONPATH")) if p)
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, env=env,
                          cwd=REPO, timeout=300)


@pytest.mark.parametrize("module, prog", [
    ("h3d_fenicsx.drivers", "h3d-point"),
    ("h3d_fenicsx.point.drivers", "h3d-point"),
    ("h3d_fenicsx.calibrate", "h3d-calibrate"),
    ("h3d_fenicsx.mesh", "h3d_fenicsx.fem.mesh"),
])
def test_python_m_old_name_runs_the_command_line(module, prog):
    result = _run("-m", module, "--help")
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith(f"usage: {prog}") or f"usage: python -m {prog}" in \
        result.stdout, result.stdout[:200]
    assert f"{module} is deprecated" in result.stderr  # shown: the warning is __main__'s


def test_python_m_point_runs_h3d_point_without_a_warning():
    result = _run("-W", "error::DeprecationWarning", "-m", "h3d_fenicsx.point", "--help")
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith("usage: h3d-point")


def test_imports_are_light():
    """The package, its sub-packages, the command-line helpers and the law/point shims
    import no DOLFINx and no MPI; the modules a demo imports to check its options import
    no Numba either; the point package does not import the calibration."""
    code = """
import sys, warnings
warnings.simplefilter("ignore", DeprecationWarning)
import h3d_fenicsx, h3d_fenicsx.law, h3d_fenicsx.point, h3d_fenicsx.fem
import h3d_fenicsx.cli, h3d_fenicsx.fem.run_control, h3d_fenicsx.law.parameters
print(sorted(m for m in ("numba", "dolfinx", "mpi4py") if m in sys.modules))
import h3d_fenicsx.point.cli, h3d_fenicsx.drivers, h3d_fenicsx.kernel, h3d_fenicsx.h3d
for name in h3d_fenicsx.point.__all__ + h3d_fenicsx.law.__all__:
    getattr(h3d_fenicsx.point if name in h3d_fenicsx.point.__all__ else h3d_fenicsx.law, name)
print(sorted(m for m in ("dolfinx", "mpi4py", "h3d_fenicsx.point.calibrate") if m in sys.modules))
"""
    result = _run("-c", code)
    assert result.returncode == 0, result.stderr
    assert result.stdout.split("\n")[:2] == ["[]", "[]"]


def test_public_api_of_the_sub_packages_resolves():
    import h3d_fenicsx.law as law
    import h3d_fenicsx.point as point
    from h3d_fenicsx.law.h3d import H3DMaterial
    from h3d_fenicsx.point.driver import PointDriver
    from h3d_fenicsx.point.laboratory import isotropic_compression

    assert law.H3DMaterial is H3DMaterial
    assert point.PointDriver is PointDriver
    assert point.isotropic_compression is isotropic_compression
    assert not any("calibrat" in name for name in point.__all__)
    for package in (law, point):
        for name in package.__all__:
            assert getattr(package, name) is not None
    with pytest.raises(AttributeError, match="no attribute 'nothing'"):
        point.nothing  # noqa: B018


@pytest.mark.fem
def test_public_api_of_fem_resolves():
    require("dolfinx")
    import h3d_fenicsx.fem as fem
    from h3d_fenicsx.fem.triaxial import run_triaxial

    assert fem.run_triaxial is run_triaxial
    for name in fem.__all__:
        assert getattr(fem, name) is not None
