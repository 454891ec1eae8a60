"""``python -m solver`` runs the solver's command line."""

import sys

from solver.cli import main

sys.exit(main())
