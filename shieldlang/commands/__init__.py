"""One module per `shieldlang` command: `add_arguments(parser)` and `run(args) -> exit code`."""
