# PYTHON_ARGCOMPLETE_OK  (shell completion: eval "$(register-python-argcomplete geofire)")
"""The ``geofire`` command line: thin commands over the library.

``geofire`` (the installed script) and ``python -m geofire`` run the same :func:`main` over
the same command table (:data:`geofire.cli.main.COMMANDS`).
"""

from geofire.cli.main import COMMANDS, build_parser, main

__all__ = ["COMMANDS", "build_parser", "main"]
