"""One module per `rig` subcommand group; each defines ``register(subparsers)``."""
