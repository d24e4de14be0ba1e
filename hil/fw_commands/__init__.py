"""The ``omr-fw`` sub-commands that run the emulator: ``sim`` and ``tune``.

Each module exposes ``add_subparser(subparsers)``, as the firmware's own commands in
:mod:`omr_fw.commands` do, and is named in the ``omr_fw.commands`` entry-point group
(pyproject.toml): that is how ``omr-fw`` finds them without the firmware package importing the
emulator. They use only the firmware's public names (:mod:`omr_fw.cli_options` for the shared
flags). Heavy imports (the SIL harness, the offline maths, matplotlib) happen inside the command
functions, so listing them in ``omr-fw --help`` stays cheap.
"""
