"""Deprecated name of :mod:`h3d_fenicsx.point.calibrate`, kept for one release.

Importing it warns (``DeprecationWarning``) and gives the very module object of
:mod:`h3d_fenicsx.point.calibrate`; ``python -m h3d_fenicsx.calibrate`` runs ``h3d-calibrate``.
"""

import sys
import warnings

from h3d_fenicsx.point import calibrate as _module

MESSAGE = ("h3d_fenicsx.calibrate is deprecated: use h3d_fenicsx.point.calibrate (the command "
           "line: 'h3d-calibrate' or 'python -m h3d_fenicsx.point.calibrate')")

if __name__ == "__main__":
    warnings.warn(MESSAGE, DeprecationWarning, stacklevel=1)
    sys.exit(_module.main())
warnings.warn(MESSAGE, DeprecationWarning, stacklevel=2)
sys.modules[__name__] = _module
