"""`python -m quadctl`: the same entry point as the `quadctl` script."""

import sys

from quadctl.cli import main

sys.exit(main())
