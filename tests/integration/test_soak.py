"""A short fault soak (``benchmarks.soak``, issue 21 item 3): ten ``mrplan run --execute``
runs under seeded random fault schedules (greenhouse setups and a generated greenhouse),
each checked by the independent validator against the mission in force and by the robots'
reports. No run may hang, leave a process, lose or double an action, or break a rule.

The findings still open (docs/distributed.md, "Open findings of the fault soak") are in
``KNOWN``, each by a pattern of its own text (not a class's). A run whose every finding of
the classes invalid and lost is one of them makes the test an expected failure naming the
runs and their replay commands; any other finding fails it, and a hung, orphan, error or
doubled run always does. A fixed finding leaves ``KNOWN``, so that it never comes back
unseen.
"""

from __future__ import annotations

import json
import re
import shutil
import sys
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks.soak import FAILURES, line, soak  # noqa: E402
from benchmarks.soak_check import CLASSES  # noqa: E402
from benchmarks.soak_draw import KINDS, draw  # noqa: E402

#: where the directories of failed runs are copied (out/ is not tracked)
KEPT = ROOT / "out" / "soak" / "test-failures"
#: nine cases of the setups that draw every fault kind between them, and a generated one
SEEDS = range(354, 363)
#: the classes whose findings may be open ones: a hung, orphan, error or doubled run always
#: fails (an action done by two robots is fixed: a robot out of reach checks in first)
MASKABLE = ("invalid", "lost")
_FINISH = r"\('[^']+', [-\d.]+, [-\d.]+\)"
#: the open findings: (class, pattern of the finding's text, the fault kinds of which one
#: must be in the run or None, what it is)
KNOWN: tuple[tuple[str, str, tuple[str, ...] | None, str], ...] = (
    ("invalid", r"^location '[^']+': occupancy \d+ exceeds its capacity \d+ ", ("drop", "corrupt"),
     "the workspace overfilled after lost or garbled events"),
    ("lost", rf"^\S+: finished by the reports \(\[{_FINISH}\]\), not done in the plan$", None,
     "an action finished once by its robot's reports refused after a revision moved it: "
     "the work is not in the report"),
    ("invalid", r"^\d+ actions abandoned \(nothing can move any more: .*\) though no fault "
                r"took a robot for good$", None,
     "the broker ends 'nothing can move any more' with every robot alive, after a refused "
     "finish"),
)


def _index(name: str) -> str:
    """The plant index of an action or task name: 'l_E(7.1.1)' -> '(7.1.1)'."""
    return name[name.rfind("("):]


def _matches(kind: str, finding: str, run: dict[str, Any]) -> bool:
    return any(k == kind and re.search(p, finding) and (ks is None or set(ks) & set(run["kinds"]))
               for k, p, ks, _ in KNOWN)


def known(kind: str, finding: str, run: dict[str, Any]) -> bool:
    """Whether a finding is one of the open ones, or the direct echo of one in the same run:
    the broker's exit 7 (a rule broken) on an open capacity finding, a plant left incomplete
    (nothing in the report) whose action's finish was refused."""
    found = run["findings"]
    if kind == "invalid" and finding == "mrplan run exited 7 with a plan written":
        return any(_matches("invalid", f, run) for f in found.get("invalid", [])
                   if "exceeds its capacity" in f)
    if kind == "lost" and finding.startswith("tasks neither done nor reported not done: "):
        tasks = finding.split(": ", 1)[1].split(";", 1)[0]
        refused = {_index(f.split(":", 1)[0]) for f in found.get("lost", [])
                   if _matches("lost", f, run)}
        return " more" not in tasks and {_index(t) for t in tasks.split(", ")} <= refused
    return _matches(kind, finding, run)


def open_findings_only(run: dict[str, Any]) -> bool:
    """Whether every finding of a failed run is an open one (never for hung, orphan, error)."""
    return all(k in MASKABLE and all(known(k, f, run) for f in fs)
               for k, fs in run["findings"].items() if k in FAILURES)


@pytest.mark.timeout(600)
def test_a_short_soak_has_no_hung_lost_doubled_or_invalid_run(tmp_path: Path) -> None:
    cases = [draw(s, generated_share=0.0) for s in SEEDS]
    gen = draw(3, generated_share=1.0)
    gen.mission, gen.time_limit = "gen:40:3", 1.5  # the smallest generated greenhouse
    cases.append(gen)
    for c in cases:
        c.time_limit = min(c.time_limit, 1.0)
    s = soak(cases, workers=3, root=tmp_path)
    runs = s["runs"]
    assert len(runs) == 10 and all(r["class"] in CLASSES for r in runs)
    assert {k for r in runs for k in r["kinds"]} == set(KINDS)
    failed = [r for r in runs if r["class"] in FAILURES]
    unknown = [r for r in failed if not open_findings_only(r)]
    for r in failed:  # their logs, for whoever triages them (tmp_path does not last)
        shutil.copytree(r["dir"], KEPT / Path(r["dir"]).name, dirs_exist_ok=True)
    assert not unknown, "\n".join(line(r) + "\n    every finding: " + json.dumps(
        {k: v[:8] for k, v in r["findings"].items()}, indent=1) for r in unknown)
    if failed:
        pytest.xfail("open findings (docs/distributed.md):\n" + "\n".join(line(r) for r in failed))
