"""JSON out of the CLI: to a file (its directory made) or standard output."""

from __future__ import annotations

import json
import logging
import sys
from pathlib import Path
from typing import Any

log = logging.getLogger("mrplan")


def write_json(obj: Any, out: str | None) -> None:
    text = json.dumps(obj, indent=1)
    if out:
        path = Path(out)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text + "\n", encoding="utf-8")
        log.info("wrote %s", path)
    else:
        sys.stdout.write(text + "\n")
