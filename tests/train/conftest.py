"""Fixtures for the trainer tests (helpers live in train_fixtures.py: a conftest module cannot be
imported by name when several test folders have one)."""

from train_fixtures import source  # noqa: F401  (registers the fixture)
