"""``python -m wipcart`` runs the ``wipcart`` command line."""

import sys

from wipcart.cli import main

sys.exit(main())
