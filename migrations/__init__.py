"""Marks migrations/ as the package ``app.migrations`` (pyproject.toml maps it in), so that
the Alembic scripts and alembic.ini ship in the wheel and are found with importlib.resources."""
