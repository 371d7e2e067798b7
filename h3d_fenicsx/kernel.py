"""Deprecated name of :mod:`h3d_fenicsx.law.kernel`, kept for one release.

Importing it warns (``DeprecationWarning``) and gives the very module object of
:mod:`h3d_fenicsx.law.kernel`.
"""

import sys
import warnings

from h3d_fenicsx.law import kernel as _module

MESSAGE = ("h3d_fenicsx.kernel is deprecated: import h3d_fenicsx.law.kernel")

warnings.warn(MESSAGE, DeprecationWarning, stacklevel=2)
sys.modules[__name__] = _module
