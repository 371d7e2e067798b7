"""Deprecated name of :mod:`h3d_fenicsx.law.elastic`, kept for one release.

Importing it warns (``DeprecationWarning``) and gives the very module object of
:mod:`h3d_fenicsx.law.elastic`.
"""

import sys
import warnings

from h3d_fenicsx.law import elastic as _module

MESSAGE = ("h3d_fenicsx.elastic is deprecated: import h3d_fenicsx.law.elastic")

warnings.warn(MESSAGE, DeprecationWarning, stacklevel=2)
sys.modules[__name__] = _module
