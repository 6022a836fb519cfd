"""Marks locales/ as the package ``app.locales`` (pyproject.toml maps it in), so that the message
catalogues (LANG/LC_MESSAGES/messages.po) ship in the wheel and are found with importlib.resources
in any install. Not ``locale/``: that name at the top of a checkout would shadow Python's own
``locale`` module for anything run from there."""
