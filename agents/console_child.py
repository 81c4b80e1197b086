"""``mrplan run --console``: the command line of the console child the launcher starts.

The console signs with the launcher's key (an operator's controls are the launcher's to
send, as ``mrplan amend``'s are) and gets its control token in the environment, not on the
command line (another user's ``ps`` would show it), so that the launcher can print the URL.
"""

from __future__ import annotations

import secrets
import sys
from pathlib import Path
from typing import Any


def console_command(mission_id: str, port: int, proto: str, connect: list[str],
                    signing: dict[str, Any], zenoh_config: str | None
                    ) -> tuple[list[str], str, int]:
    """(the command, its token, its port)."""
    token = secrets.token_urlsafe(18)
    cmd = [sys.executable, "-m", "mrplan", "console", mission_id, "--port", str(port),
           "--listen", f"{proto}/127.0.0.1:0"]
    for e in connect:
        cmd += ["--connect", e]
    if signing.get("team") is not None and Path(signing["key"]).exists():
        cmd += ["--team", signing["team"], "--key", signing["key"]]
    if zenoh_config:
        cmd += ["--zenoh-config", zenoh_config]
    return cmd, token, port
