"""One module per ``antfield`` subcommand (each defines ``register(subparsers)``)."""
