"""``python -m mrplan``: the command line."""

from __future__ import annotations

import sys

from mrplan.cli import main

if __name__ == "__main__":
    sys.exit(main())
