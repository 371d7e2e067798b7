"""Deprecated name of the material-point drivers, kept for one release.

The module is now three: :mod:`h3d_fenicsx.point.driver` (the core: :class:`PointDriver`,
:class:`DriverOptions`, :class:`PointResults`, ...), :mod:`h3d_fenicsx.point.laboratory`
(the tests: :func:`isotropic_compression`, :func:`drained_triaxial`, ...) and
:mod:`h3d_fenicsx.point.cli` (the ``h3d-point`` command line); the triaxial step controls
are in :mod:`h3d_fenicsx.point.controls`, the shared command-line helpers in
:mod:`h3d_fenicsx.cli`. Importing this module warns (``DeprecationWarning``) and gives
their very objects; ``python -m h3d_fenicsx.point.drivers`` still runs the command line
(now ``h3d-point`` or ``python -m h3d_fenicsx.point``).
"""

import sys
import warnings

from h3d_fenicsx.cli import check_writable_folder, parameters_from_cli
from h3d_fenicsx.point.cli import TESTS, build_parser, main, run_cli
from h3d_fenicsx.point.controls import (
    _lateral,
    _shear_control,
    deviator_control,
    drained_control,
    undrained_control,
)
from h3d_fenicsx.point.driver import (
    AXES,
    COMPONENTS,
    ConvergenceError,
    DriverError,
    DriverOptions,
    PointDriver,
    PointResults,
    StepControl,
    _check_positive,
    _n_increments,
    _Recorder,
    component_control,
    plot_results,
    read_csv,
)
from h3d_fenicsx.point.laboratory import (
    PathSegment,
    drained_triaxial,
    isotropic_compression,
    isotropic_then_drained,
    make_h3d_material,
    mixed_path,
    oedometric_compression,
    undrained_triaxial,
)

__all__ = [
    "AXES", "COMPONENTS", "TESTS", "ConvergenceError", "DriverError", "DriverOptions",
    "PathSegment", "PointDriver", "PointResults", "StepControl", "build_parser",
    "check_writable_folder", "component_control", "deviator_control", "drained_control",
    "drained_triaxial", "isotropic_compression", "isotropic_then_drained", "main",
    "make_h3d_material", "mixed_path", "oedometric_compression", "parameters_from_cli",
    "plot_results", "read_csv", "run_cli", "undrained_control", "undrained_triaxial",
]
#: The private helpers other modules of the package imported from here.
_PRIVATE = (_check_positive, _n_increments, _lateral, _Recorder, _shear_control)

MESSAGE = ("h3d_fenicsx.point.drivers is deprecated: use h3d_fenicsx.point.driver (the "
           "driver), h3d_fenicsx.point.laboratory (the tests) or h3d_fenicsx.point.cli (the "
           "command line, 'h3d-point' or 'python -m h3d_fenicsx.point')")

if __name__ == "__main__":
    warnings.warn(MESSAGE, DeprecationWarning, stacklevel=1)
    sys.exit(main())
warnings.warn(MESSAGE, DeprecationWarning, stacklevel=2)
