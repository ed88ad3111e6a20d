"""One module per ``orthosis`` command; each has ``add_parser(subparsers)``."""
