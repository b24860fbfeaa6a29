"""The core (model, gait, kernel, sim, sensors, params, frames) imports no sockets, clocks, MAVLink or Zenoh."""

import ast
from pathlib import Path

import tiltrotor_sitl

CORE = ["core/model.py", "core/gait.py", "core/kernel.py", "core/sim.py", "core/sensors.py", "core/params.py", "core/frames.py"]
FORBIDDEN = {"socket", "time", "datetime", "pymavlink", "zenoh", "asyncio", "threading", "select",
             "selectors", "logging", "subprocess"}


def test_core_modules_do_no_io():
    root = Path(tiltrotor_sitl.__file__).parent
    for name in CORE:
        tree = ast.parse((root / name).read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                mods = [a.name.split(".")[0] for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                mods = [(node.module or "").split(".")[0]]
            elif isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id in {"print", "open"}:
                raise AssertionError(f"{name}:{node.lineno} calls {node.func.id}()")
            else:
                continue
            bad = FORBIDDEN.intersection(mods)
            assert not bad, f"{name}:{node.lineno} imports {bad}"
