"""The keys of a run: ``mrplan run --keys DIR`` (TLS only, from a ``mrplan keys init``
directory), or the signing keys ``mrplan run`` makes for one run.

With ``--keys``, every process the launcher starts gets its own files from DIR: its Zenoh
config (``<id>.json5``: its certificate, password and the team's access control), its
signing key (``<id>.key``) and the team file; the launcher's own session uses
``launcher.json5``. Every endpoint is ``tls/`` (the configs allow no other protocol).

Without ``--team``/``--keys``, the run's own keys (:func:`private_run_keys`) live in a
private temporary directory (0700, its files 0600) that the launcher removes when the run
ends, on an error or an interrupt too (the launcher's key left in the logs could amend a
live mission); only the team file, public keys alone, is kept in the logs.
"""

from __future__ import annotations

import logging
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

from mission.errors import Issue, MissionError

from .config import RunConfig

log = logging.getLogger("mrplan")


@dataclass(frozen=True)
class RunKeys:
    """The files of a ``keys init`` directory, for one run's processes."""

    dir: Path

    @property
    def team(self) -> Path:
        return self.dir / "team.json"

    def zenoh_config(self, member: str) -> str:
        return str(self.dir / f"{member}.json5")

    def key(self, member: str) -> Path:
        return self.dir / f"{member}.key"


def run_keys(config: RunConfig, robots: list[str]) -> RunKeys | None:
    """The ``--keys`` directory of a run, checked (MissionError: every problem, exit 2), or
    None without ``--keys``."""
    if not config.keys:
        return None
    keys = RunKeys(Path(config.keys))
    t = config.transport
    issues = [Issue("--keys", f"goes without {flag} (the directory has them)")
              for flag, given in (("--team", t.team), ("--key", t.key),
                                  ("--zenoh-config", t.zenoh_config),
                                  ("--unsigned", not config.sign)) if given]
    issues += [Issue(flag, f"{e}: with --keys every endpoint is tls/ (the configs allow no "
                           "other protocol)")
               for flag, eps in (("--listen", t.listen), ("--connect", t.connect))
               for e in eps if not e.startswith("tls/")]
    if not keys.dir.is_dir():
        issues.append(Issue("--keys", f"{keys.dir} is not a directory (mrplan keys init "
                            "writes one)"))
    else:
        wanted = [keys.team] + [p for m in ("broker", *robots, "launcher")
                                for p in (keys.key(m), Path(keys.zenoh_config(m)))]
        issues += [Issue("--keys", f"no {p} (mrplan keys init --robots "
                         f"{','.join(robots)} writes it)") for p in wanted if not p.is_file()]
    if issues:
        raise MissionError(issues)
    return keys


def private_run_keys(logs: Path, robots: list[str], mission_id: str
                     ) -> tuple[Path, Path, dict[str, Path]]:
    """New signing keys for one run: (the private directory, the team file in ``logs``,
    member -> key file). The directory is made by :func:`tempfile.mkdtemp` (0700, under
    ``$TMPDIR``), never in the logs; :func:`remove_run_keys` removes it."""
    from transport.teamkeys import write_signing_keys

    d = Path(tempfile.mkdtemp(prefix=f"mrplan-{mission_id}-keys-"))
    try:
        made = write_signing_keys(d, robots, mission_id)
        logs.mkdir(parents=True, exist_ok=True)
        team = logs / "team.json"
        shutil.copyfile(made.pop("team"), team)
    except BaseException:
        remove_run_keys(d)
        raise
    return d, team, made


def remove_run_keys(d: Path) -> None:
    """Remove a run's private key directory (what cannot be removed is logged)."""
    shutil.rmtree(d, onerror=lambda _f, path, exc: log.warning(
        "could not remove %s: %s", path, exc[1]))
