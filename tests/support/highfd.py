"""Run a module with its file descriptors numbered above 1024: ``python highfd.py N -m MODULE ARGS``
opens N descriptors on /dev/null first (raising RLIMIT_NOFILE's soft limit to the hard one), so
every socket the module opens gets a number select() cannot take (FD_SETSIZE = 1024)."""

from __future__ import annotations

import os
import resource
import runpy
import sys

n = int(sys.argv[1])
assert sys.argv[2] == "-m", "usage: highfd.py N -m MODULE ARGS..."
soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
resource.setrlimit(resource.RLIMIT_NOFILE, (hard, hard))
held = [os.open(os.devnull, os.O_RDONLY) for _ in range(n)]
module = sys.argv[3]
sys.argv = [module, *sys.argv[4:]]
runpy.run_module(module, run_name="__main__", alter_sys=True)
