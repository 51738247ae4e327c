"""One module per ``mlo`` subcommand (see :mod:`pipeline.cli`)."""
