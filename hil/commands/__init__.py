"""One module per ``omr-hil`` sub-command; each exposes ``add_subparser(subparsers)``.

:mod:`hil.cli` lists them in the order ``omr-hil --help`` shows them. What several share lives in
the underscore modules: the plant options and their loading (:mod:`hil.commands._common`), and
running the emulator in real time (:mod:`hil.commands._realtime`). Buses are opened as
``omr-fw`` opens them, through :mod:`omr_fw.busio`.
"""
