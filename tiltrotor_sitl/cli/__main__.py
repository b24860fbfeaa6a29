"""``python -m tiltrotor_sitl.cli``: the same command line as the ``tiltrotor-sitl`` script."""

import sys

from .main import main

if __name__ == "__main__":  # a spawned process (a sweep's local Dask workers) re-imports this module
    sys.exit(main())
