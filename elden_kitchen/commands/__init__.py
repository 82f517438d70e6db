"""Subcommands of the `elden-kitchen` CLI, one module each (see elden_kitchen/cli.py)."""
