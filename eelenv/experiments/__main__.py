"""``python -m eelenv.experiments`` is ``eelenv sweep``."""

import sys

from .cli import main

sys.exit(main())
