"""``python -m hybrid_drive.cli``."""

import sys

from . import main

sys.exit(main())
