"""``python -m swarm``: the same command line as ``swarm``."""

import sys

from swarm.cli import main

sys.exit(main())
