"""Shared test setup: the tests directory on sys.path (``from validator import check_plan``)."""

from __future__ import annotations

import sys
from pathlib import Path

TESTS = Path(__file__).resolve().parent
if str(TESTS) not in sys.path:
    sys.path.insert(0, str(TESTS))

# CI runs the property tests on hypothesis's fixed examples (a run reproduces the last one);
# locally each run draws new ones and so keeps looking for counterexamples
try:
    import os

    from hypothesis import settings

    settings.register_profile("ci", derandomize=True, print_blob=True)
    if os.environ.get("CI"):
        settings.load_profile("ci")
except ImportError:  # pragma: no cover - hypothesis is a dev dependency
    pass
