"""``python -m cli``: the ``stamp`` command (what local worker launchers run)."""

import sys

from cli.main import main

sys.exit(main())
