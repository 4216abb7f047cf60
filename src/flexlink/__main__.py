"""``python -m flexlink``: the same as the ``flexlink`` command."""

from flexlink.cli import main

main()
