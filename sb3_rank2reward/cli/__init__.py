"""
The ``sb3-r2r`` command line: ``demo``, ``record-demos``, ``index-videos``, ``fit-ranker``, ``eval-ranker`` and
``train``, one module per command (group). Nothing in the package imports this one: it is the top layer.
"""

from sb3_rank2reward.cli.app import USER_ERRORS, build_parser, main

__all__ = ["USER_ERRORS", "build_parser", "main"]
