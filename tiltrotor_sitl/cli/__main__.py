"""``python -m tiltrotor_sitl.cli``: the same command line as the ``tiltrotor-sitl`` script."""

import sys

from .main import main

sys.exit(main())
