"""One module per ``omr-fw`` sub-command; each exposes ``add_subparser(subparsers)``.

Heavy or optional imports (the offline maths, the SIL harness, matplotlib) happen inside the
command functions, so ``omr-fw --help`` and the on-target commands load none of them.
"""
