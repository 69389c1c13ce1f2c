"""Subcommands of ``evplan``.

Each module here defines ``HELP`` (one line), ``add_arguments(parser)`` and ``run(args) -> int``,
and keeps its heavy imports inside ``run`` so that ``evplan --help`` stays fast.
"""
