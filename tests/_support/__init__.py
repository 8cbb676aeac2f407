"""Helpers shared by tests in several directories (imported as ``_support``: tests/ is on sys.path via conftest)."""
