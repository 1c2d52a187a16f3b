"""``python -m hqsym.cli``: the command line."""

import sys

from hqsym.cli import main

sys.exit(main())
