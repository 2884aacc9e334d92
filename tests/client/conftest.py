"""The client's and the MCP server's tests run against real `serve --demo` consoles: the browser
tests' fixtures (tests/e2e/conftest.py) start them, and the page for Confirm."""
from tests.e2e.conftest import (TOKEN, browser_factory, console, demo_data, page_factory,  # noqa: F401
                                playwright_instance)
