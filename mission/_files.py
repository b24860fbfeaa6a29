"""Reading a mission script's input file (a QGC .plan) safely: a small regular file or one
MissionError line naming the path and why not.
"""

from __future__ import annotations

import os
import stat

from _vehicle import MissionError


#: an input file (a .plan) is at most this big: a 1000-item QGC plan is ~0.5 MB
INPUT_MAX_BYTES = 8 << 20


def read_input_file(path: str, cap_bytes: int = INPUT_MAX_BYTES) -> bytes:
    """The bytes of a small regular file, or MissionError naming the path and why not: a FIFO,
    device (/dev/zero) or folder is refused before it is opened, and at most cap+1 bytes are
    read, so no input file can hang or exhaust the script.  The same rule as the simulator's
    tiltrotor_sitl/core/safe_files.py, kept here because these scripts never import the simulator."""
    try:
        st = os.stat(path)
        if not stat.S_ISREG(st.st_mode):
            kind = "a folder" if stat.S_ISDIR(st.st_mode) else "a FIFO" if stat.S_ISFIFO(st.st_mode) else \
                "a device" if stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode) else "not a regular file"
            raise MissionError(f"{path}: is {kind}, not a regular file")
        if st.st_size > cap_bytes:
            raise MissionError(f"{path}: {st.st_size} bytes, larger than the {cap_bytes} allowed")
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
        try:
            if not stat.S_ISREG(os.fstat(fd).st_mode):
                raise MissionError(f"{path}: not a regular file")
            data = b""
            while len(data) <= cap_bytes and (chunk := os.read(fd, cap_bytes + 1 - len(data))):
                data += chunk
        finally:
            os.close(fd)
    except FileNotFoundError:
        raise MissionError(f"{path}: no such file") from None
    except (OSError, ValueError) as exc:
        raise MissionError(f"{path}: cannot read it: {getattr(exc, 'strerror', None) or exc}") from None
    if len(data) > cap_bytes:
        raise MissionError(f"{path}: grew beyond the {cap_bytes} bytes allowed while being read")
    return data
