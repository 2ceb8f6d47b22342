"""``python -m anatoface``: the command line (same as the ``anatoface`` script)."""

from .cli import main

main()
