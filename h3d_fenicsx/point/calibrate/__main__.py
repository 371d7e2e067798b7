"""``python -m h3d_fenicsx.point.calibrate``: the command line ``h3d-calibrate``."""

import sys

from h3d_fenicsx.point.calibrate.cli import main

if __name__ == "__main__":
    sys.exit(main())
