#!/usr/bin/env python3
"""Upload a mission and fly it in AUTO.MISSION, reporting each item reached.

The mission comes from a QGroundControl ``.plan`` file (its SimpleItems), or from arguments:
``--wp NORTH,EAST,ALT`` (metres from home, altitude above home; repeatable), which becomes
TAKEOFF, the waypoints, then LAND (or RTL with --end rtl, nothing with --end none).

The story: connect, wait for health, upload (MISSION_COUNT / MISSION_REQUEST_INT /
MISSION_ITEM_INT / MISSION_ACK), arm, AUTO.MISSION, follow MISSION_ITEM_REACHED to the last
item, and (when the mission ends on the ground) wait for the disarm.

MAVLink only (pymavlink), so it flies PX4 SITL too:
    python mission/waypoints.py --wp 5,0,3 --wp 5,5,3 --wp 0,5,3
    python mission/waypoints.py --plan survey.plan

Exit codes: 0 every item reached; 1 failed (the reason on stderr); 2 bad arguments.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common as m  # noqa: E402
from _files import read_input_file  # noqa: E402
from _vehicle import Vehicle, connect, mavlink  # noqa: E402
from tiltrotor_sitl.argtypes import positive_float  # noqa: E402

NAMES = {mavlink.MAV_CMD_NAV_TAKEOFF: "TAKEOFF", mavlink.MAV_CMD_NAV_WAYPOINT: "WAYPOINT",
         mavlink.MAV_CMD_NAV_LAND: "LAND", mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH: "RETURN_TO_LAUNCH",
         mavlink.MAV_CMD_NAV_LOITER_TIME: "LOITER_TIME"}


@dataclass
class Item:
    command: int
    frame: int
    params: tuple[float, float, float, float]
    lat_deg: float
    lon_deg: float
    alt_m: float
    autocontinue: int = 1

    @property
    def name(self) -> str:
        return NAMES.get(self.command, f"command {self.command}")


# ---------------------------------------------------------------------- building the mission
def items_from_plan(path: Path) -> list[Item]:
    """The SimpleItems of a QGC .plan (JSON); anything else is refused with its index."""
    raw = read_input_file(str(path))
    try:
        plan = json.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise m.MissionError(f"{path} is not UTF-8 text (byte {exc.start})") from None
    except RecursionError:
        raise m.MissionError(f"{path} is nested too deep to be a QGroundControl plan") from None
    except ValueError as exc:
        raise m.MissionError(f"{path} is not JSON: {exc}") from None
    if not isinstance(plan, dict) or plan.get("fileType") != "Plan" or not isinstance(plan.get("mission"), dict):
        raise m.MissionError(f"{path} is not a QGroundControl plan (fileType 'Plan' with a 'mission')")
    listed = plan["mission"].get("items", [])
    if not isinstance(listed, list):
        raise m.MissionError(f"{path}: mission.items is not a list")
    items = []
    for i, it in enumerate(listed):
        if not isinstance(it, dict) or it.get("type") != "SimpleItem":
            kind = it.get("type") if isinstance(it, dict) else type(it).__name__
            raise m.MissionError(f"{path}: item {i} is a {kind!r} (e.g. a survey); "
                                 "only SimpleItems can be flown from this script")
        try:
            params = it.get("params", [])
            p = [math.nan if x is None else float(x) for x in (params if isinstance(params, list) else [params])]
            if len(p) != 7:
                raise m.MissionError(f"{path}: item {i} has {len(p)} params, expected 7")
            items.append(Item(int(it["command"]), int(it.get("frame", mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT)),
                              (p[0], p[1], p[2], p[3]), p[4], p[5], p[6], int(bool(it.get("autoContinue", True)))))
        except (KeyError, TypeError, ValueError, OverflowError) as exc:
            what = f"no {exc}" if isinstance(exc, KeyError) else str(exc)
            raise m.MissionError(f"{path}: item {i} is malformed ({what})") from None
    if not items:
        raise m.MissionError(f"{path}: the mission has no items")
    return items


def items_from_args(waypoints: list[tuple[float, float, float]], home: tuple[float, float, float],
                    end: str) -> list[Item]:
    """TAKEOFF, WAYPOINTs (north/east metres from home -> lat/lon via pymap3d), then LAND/RTL."""
    import pymap3d
    lat0, lon0, alt0 = home
    frame = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT
    nan = math.nan
    first_alt = waypoints[0][2]
    items = [Item(mavlink.MAV_CMD_NAV_TAKEOFF, frame, (0, 0, 0, nan), lat0, lon0, first_alt)]
    for n, e, alt in waypoints:
        lat, lon, _ = pymap3d.ned2geodetic(n, e, 0.0, lat0, lon0, alt0)
        items.append(Item(mavlink.MAV_CMD_NAV_WAYPOINT, frame, (0, 0.5, 0, nan), float(lat), float(lon), alt))
    if end == "land":
        last = items[-1]
        items.append(Item(mavlink.MAV_CMD_NAV_LAND, frame, (0, 0, 0, nan), last.lat_deg, last.lon_deg, 0.0))
    elif end == "rtl":
        items.append(Item(mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, frame, (0, 0, 0, 0), 0.0, 0.0, 0.0))
    return items


# ---------------------------------------------------------------------- the protocol
def upload(v: Vehicle, items: list[Item], *, vehicle_s: float = 10.0) -> None:
    """MISSION_COUNT, then answer each MISSION_REQUEST(_INT) with MISSION_ITEM_INT, until MISSION_ACK."""
    m.say(f"uploading {len(items)} items ...")
    result: list[int] = []

    def on_message(msg) -> None:
        kind = msg.get_type()
        if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST") and getattr(msg, "mission_type", 0) == 0:
            if not 0 <= msg.seq < len(items):
                return
            it = items[msg.seq]
            v.conn.mav.mission_item_int_send(
                v.system, v.component, msg.seq, it.frame, it.command, 0, it.autocontinue, *it.params,
                int(round(it.lat_deg * 1e7)), int(round(it.lon_deg * 1e7)), it.alt_m, 0)
        elif kind == "MISSION_ACK" and getattr(msg, "mission_type", 0) == 0:
            result.append(msg.type)

    requested: list[int] = []
    v.listeners.append(lambda msg: requested.append(1) if msg.get_type().startswith("MISSION_REQUEST") else None)
    v.listeners.append(on_message)
    try:
        # resend the count only while the vehicle has not started asking for items: a second
        # MISSION_COUNT in the middle of a transfer would restart (or cancel) it
        for attempt in range(3):
            v.conn.mav.mission_count_send(v.system, v.component, len(items), 0)
            try:
                v.wait_for(lambda: bool(result) or bool(requested), "MISSION_REQUEST_INT", vehicle_s=2.0)
                break
            except m.MissionError:
                if attempt == 2:
                    raise m.MissionError("mission upload: the vehicle never asked for an item") from None
        v.wait_for(lambda: bool(result), "MISSION_ACK", vehicle_s=vehicle_s)
    finally:
        del v.listeners[-2:]
    if result[-1] != mavlink.MAV_MISSION_ACCEPTED:
        name = mavlink.enums["MAV_MISSION_RESULT"][result[-1]].name
        raise m.MissionError(f"mission upload refused: {name}")
    m.say("mission accepted")


def _waypoint(text: str) -> tuple[float, float, float]:
    try:
        n, e, alt = (float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected NORTH,EAST,ALT in metres, got {text!r}") from None
    if not all(math.isfinite(x) for x in (n, e, alt)) or alt <= 0:
        raise argparse.ArgumentTypeError(f"finite numbers with ALT > 0, got {text!r}")
    return n, e, alt




def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    m.add_common_arguments(p)
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--plan", metavar="FILE",
                     help="a QGroundControl .plan file (checked before connecting: a bad file is a usage error)")
    src.add_argument("--wp", type=_waypoint, action="append", metavar="NORTH,EAST,ALT",
                     help="a waypoint in metres from home, altitude above home (repeatable)")
    p.add_argument("--end", choices=("land", "rtl", "none"), default="land",
                   help="with --wp: what follows the last waypoint (default land)")
    p.add_argument("--timeout", type=positive_float, default=600.0, metavar="S",
                   help="vehicle seconds allowed for the whole mission (default 600)")
    args = p.parse_args(argv)
    if args.plan is not None:
        # read and checked before connecting: a malformed plan is a usage error, one line, exit 2
        try:
            args.plan = items_from_plan(Path(args.plan))
        except m.MissionError as exc:
            print(f"{p.prog}: error: --plan {exc}", file=sys.stderr, flush=True)
            return m.EXIT_USAGE
    return m.run_mission(lambda: fly(args))


def fly(args: argparse.Namespace) -> int:
    items = args.plan  # already read and checked by the argument parser (None with --wp)
    with connect(args.url, wall_s=args.connect_timeout) as v:
        m.wait_for_health(v)
        if items is None:
            items = items_from_args(args.wp, v.home, args.end)
        upload(v, items)

        reached: list[int] = []
        current: list[int] = [-1]

        def on_message(msg) -> None:
            kind = msg.get_type()
            if kind == "MISSION_ITEM_REACHED" and msg.seq not in reached:
                reached.append(msg.seq)
                it = items[msg.seq] if msg.seq < len(items) else None
                m.say(f"reached item {msg.seq + 1}/{len(items)} ({it.name if it else '?'}) "
                      f"at t = {v.now_ms / 1000:.1f} s")
            elif kind == "MISSION_CURRENT" and msg.seq != current[0]:
                current[0] = msg.seq
                if msg.seq < len(items):
                    m.say(f"flying item {msg.seq + 1}/{len(items)} ({items[msg.seq].name})")

        v.listeners.append(on_message)
        m.arm(v)
        m.set_mode(v, "AUTO.MISSION")
        last = len(items) - 1
        v.wait_for(lambda: last in reached, f"MISSION_ITEM_REACHED of the last item ({last + 1})",
                   vehicle_s=args.timeout)
        missed = sorted(set(range(len(items))) - set(reached))
        if items[-1].command in (mavlink.MAV_CMD_NAV_LAND, mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH):
            v.wait_for(lambda: not v.armed, "the disarm after landing", vehicle_s=120.0)
            m.say("landed and disarmed")
        if missed:
            raise m.MissionError(f"the mission ended without MISSION_ITEM_REACHED for item(s) "
                                 f"{', '.join(str(i + 1) for i in missed)}")
        m.say(f"mission complete: {len(reached)}/{len(items)} items reached")
        return m.EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
