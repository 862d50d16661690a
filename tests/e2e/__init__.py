"""End-to-end tests: the mock autopilot on loopback (a package, so its conftest does not shadow tests/conftest.py)."""
