"""Recordings of runs as MCAP files that Foxglove opens (``--record FILE.mcap``).

Optional: the ``telemetry`` extra (``pip install 'omr-fw[telemetry]'``) brings the Foxglove SDK,
and nothing here is imported unless ``--record`` is given, so the on-target path loads none of
it. :mod:`omr_fw.telemetry.recording` writes the topics; :mod:`omr_fw.telemetry.background`
moves the writing off the real-time loop of ``omr-fw run``.
"""
