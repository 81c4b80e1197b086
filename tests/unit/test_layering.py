"""The optimizer's core imports without the network layer (the processes wrap it)."""

from __future__ import annotations

import subprocess
import sys


def test_mission_and_search_import_without_zenoh():
    code = (
        "import sys\n"
        "import mission.problem, mission.decompose, mission.schedule, agents.search.greedy\n"
        "import mission.plan, mission.replan, mission.plots\n"
        "import agents.search, agents.search.solve, agents.search.cbm\n"
        "import scenarios, scenarios.greenhouse\n"
        "bad = [m for m in ('zenoh', 'transport', 'agents.robot', 'agents.broker') "
        "if m in sys.modules]\n"
        "print(','.join(bad))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, check=True)
    assert out.stdout.strip() == ""
