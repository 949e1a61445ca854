"""``python -m gcs.sim``: the ``gcs sim`` command without the rest of the CLI."""

import sys

from gcs.cli.sim import main

if __name__ == "__main__":
    sys.exit(main())
