"""Deprecated name of :mod:`h3d_fenicsx.fem.triaxial`, kept for one release.

Importing it warns (``DeprecationWarning``) and gives the very module object of
:mod:`h3d_fenicsx.fem.triaxial`.
"""

import sys
import warnings

from h3d_fenicsx.fem import triaxial as _module

MESSAGE = ("h3d_fenicsx.triaxial is deprecated: import h3d_fenicsx.fem.triaxial")

warnings.warn(MESSAGE, DeprecationWarning, stacklevel=2)
sys.modules[__name__] = _module
