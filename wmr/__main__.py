"""``python -m wmr``: the ``wmr`` command."""

import sys

from wmr.runtime.cli.main import main

sys.exit(main())
