"""Deprecated name of :mod:`h3d_fenicsx.fem.mesh`, kept for one release.

Importing it warns (``DeprecationWarning``) and gives the very module object of
:mod:`h3d_fenicsx.fem.mesh`; ``python -m h3d_fenicsx.mesh`` runs ``python -m h3d_fenicsx.fem.mesh``.
"""

import sys
import warnings

from h3d_fenicsx.fem import mesh as _module

MESSAGE = ("h3d_fenicsx.mesh is deprecated: use h3d_fenicsx.fem.mesh (the command line: "
           "'python -m h3d_fenicsx.fem.mesh')")

if __name__ == "__main__":
    warnings.warn(MESSAGE, DeprecationWarning, stacklevel=1)
    sys.exit(_module.main())
warnings.warn(MESSAGE, DeprecationWarning, stacklevel=2)
sys.modules[__name__] = _module
