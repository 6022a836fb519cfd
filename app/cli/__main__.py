"""``python -m app.cli``, as the ``jpal`` command."""

from app.cli import main

main()
