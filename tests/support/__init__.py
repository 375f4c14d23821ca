"""Helpers shared by the test folders (importable as ``support.<module>``: tests/conftest.py puts tests/ on sys.path)."""
