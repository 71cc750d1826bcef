"""``python -m quadopt`` runs the command line."""

import sys

from quadopt.cli import main

sys.exit(main())
