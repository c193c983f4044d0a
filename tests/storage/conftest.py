import pytest


@pytest.fixture(autouse=True)
def _on_both_databases(database):
    """Every storage test runs on SQLite and on PostgreSQL."""
