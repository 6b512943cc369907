"""`python -m quadctl`: the same entry point as the `quadctl` script."""

import sys

from quadctl.cli.main import main

sys.exit(main())
