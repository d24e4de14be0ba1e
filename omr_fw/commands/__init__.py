"""One module per firmware sub-command of ``omr-fw``; each exposes ``add_subparser(subparsers)``.

The commands that run the emulator (``sim``, ``tune``) are not here but in
:mod:`hil.fw_commands`, found through entry points (:mod:`omr_fw.cli`). Heavy or optional
imports (the offline maths, matplotlib) happen inside the command functions, so
``omr-fw --help`` and the on-target commands load none of them.
"""
