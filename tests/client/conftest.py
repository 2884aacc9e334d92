"""The client's tests run against real `serve --demo` consoles, started by the browser tests'
fixtures (tests/e2e/conftest.py). The browser itself is only in tests/e2e (one Playwright per
session: a second would start inside the first's event loop)."""
from tests.e2e.conftest import TOKEN, console, demo_data  # noqa: F401
