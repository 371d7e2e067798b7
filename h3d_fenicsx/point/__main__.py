"""``python -m h3d_fenicsx.point``: the ``h3d-point`` command line (:mod:`.point.cli`)."""

import sys

from h3d_fenicsx.point.cli import main

sys.exit(main())
