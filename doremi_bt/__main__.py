"""``python -m doremi_bt``: the ``doremi-bt`` command line."""

import sys

from doremi_bt.cli import main

if __name__ == "__main__":
    sys.exit(main())
