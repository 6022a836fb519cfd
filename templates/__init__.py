"""Marks templates/ as the package ``app.templates`` (pyproject.toml maps it in), so that the
Jinja templates ship in the wheel and are found with importlib.resources in any install."""
