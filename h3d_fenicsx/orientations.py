"""Deprecated name of :mod:`h3d_fenicsx.law.orientations`, kept for one release.

Importing it warns (``DeprecationWarning``) and gives the very module object of
:mod:`h3d_fenicsx.law.orientations`.
"""

import sys
import warnings

from h3d_fenicsx.law import orientations as _module

MESSAGE = ("h3d_fenicsx.orientations is deprecated: import h3d_fenicsx.law.orientations")

warnings.warn(MESSAGE, DeprecationWarning, stacklevel=2)
sys.modules[__name__] = _module
