"""``python -m mrplan``: the command line."""

from __future__ import annotations

import sys

if __name__ == "__main__":
    from agents.interrupt import early

    early()  # SIGTERM during the imports: exit 130, as in every later phase

from mrplan.cli import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
