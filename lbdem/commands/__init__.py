"""Subcommands of the ``lbdem`` command line; see :mod:`lbdem.cli`."""
