"""Helpers shared by the test folders, imported as ``support.<module>`` (tests/conftest.py puts tests/ on sys.path)."""
