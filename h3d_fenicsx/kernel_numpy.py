"""Deprecated name of :mod:`h3d_fenicsx.law.kernel_numpy`, kept for one release.

Importing it warns (``DeprecationWarning``) and gives the very module object of
:mod:`h3d_fenicsx.law.kernel_numpy`.
"""

import sys
import warnings

from h3d_fenicsx.law import kernel_numpy as _module

MESSAGE = ("h3d_fenicsx.kernel_numpy is deprecated: import h3d_fenicsx.law.kernel_numpy")

warnings.warn(MESSAGE, DeprecationWarning, stacklevel=2)
sys.modules[__name__] = _module
