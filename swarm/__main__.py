"""``python -m swarm``: the same command line as ``swarm``."""

import sys

from swarm.cli import main

if __name__ == "__main__":  # not when a worker process imports the main module
    sys.exit(main())
