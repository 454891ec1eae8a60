"""``python -m cornersim`` runs the command line."""

import sys

from cornersim.cli import main

sys.exit(main())
