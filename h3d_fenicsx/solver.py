"""Deprecated name of :mod:`h3d_fenicsx.fem.solver`, kept for one release.

Importing it warns (``DeprecationWarning``) and gives the very module object of
:mod:`h3d_fenicsx.fem.solver`.
"""

import sys
import warnings

from h3d_fenicsx.fem import solver as _module

MESSAGE = ("h3d_fenicsx.solver is deprecated: import h3d_fenicsx.fem.solver")

warnings.warn(MESSAGE, DeprecationWarning, stacklevel=2)
sys.modules[__name__] = _module
