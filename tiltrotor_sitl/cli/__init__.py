"""The command line (``tiltrotor-sitl`` / ``python -m tiltrotor_sitl.cli``): see :mod:`.main`.

``main`` is re-exported so a console script installed before the move
(``from tiltrotor_sitl.cli import main``) keeps working.
"""

from .main import main  # noqa: F401
