"""Deprecated name of :mod:`h3d_fenicsx.law.parameters`, kept for one release.

Importing it warns (``DeprecationWarning``) and gives the very module object of
:mod:`h3d_fenicsx.law.parameters`.
"""

import sys
import warnings

from h3d_fenicsx.law import parameters as _module

MESSAGE = ("h3d_fenicsx.parameters is deprecated: import h3d_fenicsx.law.parameters")

warnings.warn(MESSAGE, DeprecationWarning, stacklevel=2)
sys.modules[__name__] = _module
