"""``python -m hil.review``: see :mod:`hil.review.cli`."""

from hil.review.cli import main

raise SystemExit(main())
