"""``python -m goc_framework.cli``: the ``goc`` command."""

import sys

from goc_framework.cli import main

sys.exit(main())
