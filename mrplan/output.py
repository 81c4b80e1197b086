"""JSON out of the CLI: to a file (its directory made) or standard output; a finished plan is
never lost (if the file cannot be written, the JSON goes to standard output)."""

from __future__ import annotations

import json
import logging
import sys
from pathlib import Path
from typing import Any

log = logging.getLogger("mrplan")


class NotWritten(Exception):
    """The result could not be written to ``--out``; it went to standard output instead."""


def write_json(obj: Any, out: str | None) -> None:
    """The JSON to ``out`` (its directory made) or standard output. If writing fails, say so
    on standard error, print the JSON on standard output and raise NotWritten (exit 6)."""
    text = json.dumps(obj, indent=1)
    if out:
        path = Path(out)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(text + "\n", encoding="utf-8")
        except OSError as exc:
            print(f"mrplan: could not write {out} ({exc.strerror or exc}); the JSON follows "
                  "on standard output", file=sys.stderr)
            sys.stdout.write(text + "\n")
            sys.stdout.flush()
            raise NotWritten(out) from None
        log.info("wrote %s", path)
    else:
        sys.stdout.write(text + "\n")
