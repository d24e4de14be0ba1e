"""Robustness campaigns: many SIL runs over a spread of plants, designs, rates and faults.

One module a job: :mod:`~hil.campaign.spec` reads the campaign file, :mod:`~hil.campaign.sampling`
turns it and a run index into the exact ``omr-fw sim`` command line of that run,
:mod:`~hil.campaign.worker` runs one such command line in-process (what a Dask worker executes),
:mod:`~hil.campaign.executor` schedules the runs (a plain loop or Dask ``distributed``),
:mod:`~hil.campaign.results` keeps the results table on disk (resumable) and
:mod:`~hil.campaign.report` summarises it. ``omr-fw campaign`` (:mod:`hil.fw_commands.campaign`)
ties them together.

A run is its command line: the worker parses it with ``omr-fw sim``'s own parser, so the
replay command in the results table is not a description of the run but the run itself.
"""
