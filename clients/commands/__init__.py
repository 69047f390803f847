"""One module per `c5x` sub-command.

Each module defines ``NAME``, ``HELP``, ``add_arguments(parser)`` and ``run(args) -> int``.
Adding a command is adding a file here; ``clients.cli`` discovers them.
"""
