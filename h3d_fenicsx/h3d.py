"""Deprecated name of :mod:`h3d_fenicsx.law.h3d`, kept for one release.

Importing it warns (``DeprecationWarning``) and gives the very module object of
:mod:`h3d_fenicsx.law.h3d`.
"""

import sys
import warnings

from h3d_fenicsx.law import h3d as _module

MESSAGE = ("h3d_fenicsx.h3d is deprecated: import h3d_fenicsx.law.h3d")

warnings.warn(MESSAGE, DeprecationWarning, stacklevel=2)
sys.modules[__name__] = _module
