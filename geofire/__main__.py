"""``python -m geofire``: the same command line as the ``geofire`` script."""

import sys

from geofire.cli import main

sys.exit(main())
