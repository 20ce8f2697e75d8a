"""``python -m lpre_sym.cli`` runs the command line, as ``lpre-sym`` does."""

import sys

from .app import main

sys.exit(main())
