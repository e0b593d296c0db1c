"""``python -m fjr_mj``: the ``fjr-mj`` command line."""

import sys

from fjr_mj.cli import main

sys.exit(main())
