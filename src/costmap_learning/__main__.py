"""``python -m costmap_learning``: the ``costmap-learning`` command line."""

import sys

from costmap_learning.adapters.cli import main

if __name__ == "__main__":
    sys.exit(main())
