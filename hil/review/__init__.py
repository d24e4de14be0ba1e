"""The adversarial review as a harness anyone can run: ``python -m hil.review [--quick]``.

Five classes of cases, each a class of input that can break a firmware from outside:

* ``bad-inputs`` (:mod:`hil.review.bad_inputs`): flags and files, each run in a bounded child;
* ``frame-attacks`` (:mod:`hil.review.frame_attacks`): crafted frames into the firmware in the
  SIL;
* ``fault-combinations`` (:mod:`hil.review.combos`): pairs and triples of ``--inject`` faults at
  random times;
* ``process-faults`` (:mod:`hil.review.process_faults`): signals and exceptions at every point of
  the loop and the safe stop (in process), SIGKILL and SIGSTOP of ``omr-fw run`` on an slcan pty;
* ``soak`` (:mod:`hil.soak`, reused): simulated time with random faults, RSS flat.

It prints a line per class, every failed case with the command that reproduces it, then one JSON
line; the exit status is 1 when a case failed (2 for bad flags).
"""
