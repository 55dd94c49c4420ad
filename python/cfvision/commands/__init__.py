"""Subcommands of the `cfvision` CLI, one module each (see cfvision.cli)."""
