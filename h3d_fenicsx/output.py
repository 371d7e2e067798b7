"""Deprecated name of :mod:`h3d_fenicsx.fem.output`, kept for one release.

Importing it warns (``DeprecationWarning``) and gives the very module object of
:mod:`h3d_fenicsx.fem.output`.
"""

import sys
import warnings

from h3d_fenicsx.fem import output as _module

MESSAGE = ("h3d_fenicsx.output is deprecated: import h3d_fenicsx.fem.output")

warnings.warn(MESSAGE, DeprecationWarning, stacklevel=2)
sys.modules[__name__] = _module
