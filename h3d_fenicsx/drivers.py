"""Deprecated name of the material-point drivers (now :mod:`h3d_fenicsx.point.driver`,
:mod:`h3d_fenicsx.point.laboratory` and :mod:`h3d_fenicsx.point.cli`), kept for one
release: the module object of :mod:`h3d_fenicsx.point.drivers`, with a
``DeprecationWarning``; ``python -m h3d_fenicsx.drivers`` runs ``h3d-point``.
"""

import sys
import warnings

with warnings.catch_warnings():  # one warning, this one
    warnings.simplefilter("ignore", DeprecationWarning)
    from h3d_fenicsx.point import drivers as _module

MESSAGE = ("h3d_fenicsx.drivers is deprecated: use h3d_fenicsx.point.driver (the driver), "
           "h3d_fenicsx.point.laboratory (the tests) or h3d_fenicsx.point.cli (the "
           "command line, 'h3d-point' or 'python -m h3d_fenicsx.point')")

if __name__ == "__main__":
    warnings.warn(MESSAGE, DeprecationWarning, stacklevel=1)
    sys.exit(_module.main())
warnings.warn(MESSAGE, DeprecationWarning, stacklevel=2)
sys.modules[__name__] = _module
