"""``python -m suffusion``: the command line (see :mod:`suffusion.cli`)."""

import sys

from .cli import main

sys.exit(main())
