"""``python -m gcs.cli``: the ``gcs`` command without its console script."""

import sys

from gcs.cli import main

if __name__ == "__main__":
    sys.exit(main())
