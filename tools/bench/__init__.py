"""One module per ``antfield bench`` suite (each defines ``register(subparsers)``)."""
