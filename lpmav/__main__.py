"""``python -m lpmav``: the same as the ``lpmav`` command."""
import sys

from .cli import main

sys.exit(main())
