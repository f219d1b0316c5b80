"""``python -m service.cli`` is the ``undistort`` command."""

import sys

from service.cli import main

sys.exit(main())
