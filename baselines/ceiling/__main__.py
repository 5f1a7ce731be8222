"""``python -m eelenv.baselines.ceiling``: :func:`eelenv.baselines.ceiling.main`."""

from . import main

raise SystemExit(main())
