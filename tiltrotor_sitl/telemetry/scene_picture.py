"""The README's picture of the live view's scene (``make scene-picture`` -> docs/scene.png),
drawn with matplotlib 3-D from the very entities ``scene.py`` sends to Foxglove, so the
picture cannot drift from the view: a short headless flight of the default configuration
(the paper's circle) goes through the Zenoh state payload and the logger's checks, then
through :class:`scene.SceneBuilder`; every primitive of the last scene update is drawn.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .log_schema import validate_state
from .scene import SceneBuilder, WORLD_FRAME
from .schema import encode_json, state_sample

FLIGHT_US = 6_000_000
SAMPLE_US = 20_000


def _rot(q: Mapping[str, float]) -> np.ndarray:
    w, x, y, z = q["w"], q["x"], q["y"], q["z"]
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def _v(d: Mapping[str, float]) -> np.ndarray:
    return np.array([d["x"], d["y"], d["z"]])


def flown_scene() -> tuple[dict[str, Any], dict[str, Any]]:
    """(frame_transform, scene_update with every entity) after FLIGHT_US of the default flight."""
    import orjson

    from ..core.sim import Simulation
    from ..service.sinks import VehicleStatus
    sim, builder = Simulation(), SceneBuilder()
    status = VehicleStatus(system_id=1, mode="OFFBOARD", armed=True, landed_state="IN_AIR", gait="gait1")
    tf = scene = None
    for seq in range(FLIGHT_US // SAMPLE_US):
        snap = sim.advance(SAMPLE_US // 1000)
        row, reason = validate_state(orjson.loads(encode_json(state_sample(seq, snap, status, 1))))
        assert reason is None, reason
        tf, scene = builder.update(row)
    scene = dict(scene, entities=[e for e in scene["entities"] if e["id"].endswith(("airframe", "reference"))]
                 + builder.slow_entities(1, row["t_us"]))
    return tf, scene


def draw(tf: Mapping[str, Any], scene: Mapping[str, Any], out: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    R_body, p_body = _rot(tf["rotation"]), _v(tf["translation"])

    def to_world(frame: str, pts: np.ndarray) -> np.ndarray:
        return pts if frame == WORLD_FRAME else pts @ R_body.T + p_body

    fig = plt.figure(figsize=(11, 5.5))
    ax = fig.add_axes([0.0, 0.0, 0.62, 1.0], projection="3d")
    inset = fig.add_axes([0.60, 0.05, 0.40, 0.90], projection="3d")
    for e in scene["entities"]:
        for axes in (ax, inset):
            if axes is inset and e["id"] == "ground_grid":
                continue
            for line in e.get("lines", ()):
                pts = to_world(e["frame_id"], np.array([_v(p) for p in line["points"]]))
                c = [line["color"][k] for k in "rgba"]
                lw = 0.5 if e["id"] == "ground_grid" else 2.0
                if line["type"] == 2:  # a line list: pairs
                    for a, b in zip(pts[0::2], pts[1::2]):
                        axes.plot(*np.stack([a, b]).T, color=c, lw=lw)
                elif len(pts):
                    axes.plot(*pts.T, color=c, lw=lw)
            for cyl in e.get("cylinders", ()):
                R = _rot(cyl["pose"]["orientation"])
                r = 0.5 * cyl["size"]["x"]
                ang = np.linspace(0, 2 * math.pi, 40)
                ring = np.stack([r * np.cos(ang), r * np.sin(ang), np.zeros_like(ang)], axis=1) @ R.T + _v(cyl["pose"]["position"])
                ring = to_world(e["frame_id"], ring)
                axes.plot_trisurf(*np.vstack([ring, to_world(e["frame_id"], _v(cyl["pose"]["position"])[None])]).T,
                                  color=[cyl["color"][k] for k in "rgb"], alpha=0.7)
            for arr in e.get("arrows", ()):
                R = _rot(arr["pose"]["orientation"])
                a = to_world(e["frame_id"], _v(arr["pose"]["position"])[None])[0]
                d = to_world(e["frame_id"], (R @ np.array([arr["shaft_length"] + arr["head_length"], 0, 0])
                                             + _v(arr["pose"]["position"]))[None])[0] - a
                axes.quiver(*a, *d, color=[arr["color"][k] for k in "rgb"], arrow_length_ratio=0.25)
            for s in e.get("spheres", ()):
                axes.scatter(*_v(s["pose"]["position"]), color=[s["color"][k] for k in "rgb"], s=30)
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")
    ax.set_zlabel("z up (m)")
    ax.set_title("the live view's scene: trail (cyan), reference (magenta), grid", fontsize=10, loc="left")
    g = 5.5  # the grid's half size, with a margin; z at the same scale so the rotors' tilts read true
    ax.set_xlim(-g, g)
    ax.set_ylim(-g, g)
    ax.set_zlim(-0.5, 1.5)
    ax.set_box_aspect((2 * g, 2 * g, 2.0))
    ax.set_zticks([0.0, 1.0])
    h = 0.35
    inset.set_xlim(p_body[0] - h, p_body[0] + h)
    inset.set_ylim(p_body[1] - h, p_body[1] + h)
    inset.set_zlim(p_body[2] - h, p_body[2] + h)
    inset.set_box_aspect((1, 1, 1))
    inset.set_title("airframe: discs tilted by alpha_i, thrust K_f w_i^2", fontsize=8)
    inset.tick_params(labelsize=6)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    out = Path((argv or sys.argv[1:] or ["docs/scene.png"])[0])
    draw(*flown_scene(), out)
    print(f"scene picture: {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
