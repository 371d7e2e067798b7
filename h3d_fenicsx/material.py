"""Deprecated name of :mod:`h3d_fenicsx.law.material`, kept for one release.

Importing it warns (``DeprecationWarning``) and gives the very module object of
:mod:`h3d_fenicsx.law.material`.
"""

import sys
import warnings

from h3d_fenicsx.law import material as _module

MESSAGE = ("h3d_fenicsx.material is deprecated: import h3d_fenicsx.law.material")

warnings.warn(MESSAGE, DeprecationWarning, stacklevel=2)
sys.modules[__name__] = _module
