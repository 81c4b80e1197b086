"""The console's tests: the API tests need FastAPI (the ``console`` extra), the browser tests
Chromium (Debian's, ``/usr/bin/chromium``) and Playwright's Python package; the browser
tests spawn processes, so they are marked ``slow`` like the integration tests."""

from __future__ import annotations

from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if Path(str(item.fspath)).resolve().name == "test_console_browser.py":
            item.add_marker(pytest.mark.slow)
