"""Marks static/ as the package ``app.static`` (pyproject.toml maps it in), so that the
browser assets ship in the wheel and are found with importlib.resources in any install."""
