"""Open the transport a ``--mavlink`` URL names (:mod:`.links` holds the base and the limits;
the transports import it, so the choice between them lives here, above both)."""

from __future__ import annotations

from .links import Link, LinkSpec
from .tcp_link import TcpServerLink
from .udp_link import UdpLink


def open_link(spec: LinkSpec) -> Link:
    if spec.scheme == "tcpin":
        return TcpServerLink(spec)
    return UdpLink(spec)
