"""``python -m fmaps_core``: the ``fmaps`` command line (see :mod:`fmaps_core.cli`)."""

import sys

from .cli import main

sys.exit(main())
