"""AUTOPILOT_VERSION: PX4's version word for a current PX4 release, the product's version in the
slot MAVSDK reads as the vendor version (mavlink/px4_messages.py), decoded by pymavlink."""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mav

from tiltrotor_sitl.mavlink import px4_messages as pm
from tiltrotor_sitl.mavlink.wire import Framer


class _Vehicle:
    system_id = 7


class _Tel(pm.Px4Messages):
    vehicle = _Vehicle()


def test_version_words_and_the_decoded_message():
    assert pm.pack_version(1, 15, 4, mav.FIRMWARE_VERSION_TYPE_OFFICIAL) == 0x010F04FF
    payload = _Tel()._autopilot_version()
    cls = mav.MAVLink_autopilot_version_message
    msg = mav.MAVLink(None).decode(bytearray(Framer(1).frame(cls.id, cls.crc_extra, payload)))
    fields = msg.to_dict()
    major, minor, patch, kind = pm.product_version()
    assert fields["flight_sw_version"] == fields["middleware_sw_version"] == pm.FLIGHT_SW_VERSION
    assert (fields["flight_sw_version"] >> 24, (fields["flight_sw_version"] >> 16) & 0xFF,
            (fields["flight_sw_version"] >> 8) & 0xFF) == pm.PX4_VERSION
    assert fields["flight_sw_version"] & 0xFF == mav.FIRMWARE_VERSION_TYPE_OFFICIAL
    custom = bytes(fields["flight_custom_version"])
    assert custom[:3] == bytes((patch, minor, major)) and custom[3:] == b"\0" * 5
    assert fields["uid"] == 7
    assert fields["capabilities"] & mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
