"""Subcommands of ``fcemu``: one module each (see ``protocol.cli_support``)."""
