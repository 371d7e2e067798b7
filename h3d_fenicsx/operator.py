"""Deprecated name of :mod:`h3d_fenicsx.fem.operator`, kept for one release.

Importing it warns (``DeprecationWarning``) and gives the very module object of
:mod:`h3d_fenicsx.fem.operator`.
"""

import sys
import warnings

from h3d_fenicsx.fem import operator as _module

MESSAGE = ("h3d_fenicsx.operator is deprecated: import h3d_fenicsx.fem.operator")

warnings.warn(MESSAGE, DeprecationWarning, stacklevel=2)
sys.modules[__name__] = _module
