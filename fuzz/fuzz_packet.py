"""Fuzz target: the packet decoder and the server's parser, against each other.

Promises checked for any datagram:

- :func:`robustik.protocol.decode` raises :class:`~robustik.protocol.ProtocolError` or returns a
  message whose re-encoding decodes to the same encoding (and, for the client's messages, which have
  no padding, is the datagram itself);
- :func:`robustik.protocol.parse_datagram` (the server's allocation-light path) never raises, and
  agrees with ``decode``: a header fault exactly when ``decode`` refuses the datagram or finds a
  server's message, the same session, sequence number and timestamp otherwise, the pose's reason
  of :func:`~robustik.protocol.pose_reason`, and for a valid pose a rigid transform of it.
"""

from __future__ import annotations

import math
import sys

import common

with common.instrumented(__name__ == "__main__"):
    import numpy as np

    from robustik import protocol
    from robustik.spatial import validate_pose

MAX_POSITION = 20.0  # [m]
_CLIENT = (protocol.Hello, protocol.Bye, protocol.Command)


def check(data: bytes) -> None:
    """Decode ``data`` both ways and compare (see the module docstring)."""
    try:
        msg: protocol.Message | None = protocol.decode(data)
    except protocol.ProtocolError as exc:
        assert protocol.Reason.BAD_SIZE <= exc.reason <= protocol.Reason.BAD_HEADER, exc.reason
        msg = None
    if msg is not None:
        again = msg.encode()
        assert protocol.decode(again).encode() == again
        if isinstance(msg, _CLIENT):
            assert again == data
    buf = bytearray(data[:2048].ljust(2048, b"\0"))  # the server's receive buffer
    T = np.full((4, 4), np.nan)
    kind, reason, session, seq, ts = protocol.parse_datagram(buf, min(len(data), 2048), T, MAX_POSITION)
    if not isinstance(msg, _CLIENT) or len(data) > 2048:
        assert protocol.Reason.BAD_SIZE <= reason <= protocol.Reason.BAD_HEADER, (reason, msg)
        assert np.isnan(T).all()  # untouched
        return
    assert kind == protocol.MessageType[type(msg).__name__.upper()]
    assert (session, ts) == (msg.session, msg.timestamp_ns)
    if not isinstance(msg, protocol.Command):
        assert reason == protocol.Reason.OK and seq == 0
        return
    assert seq == msg.seq
    assert reason == protocol.pose_reason(*msg.pose, MAX_POSITION)
    if reason == protocol.Reason.OK:
        validate_pose(T)  # raises InvalidInput if the matrix is not a rigid transform
        np.testing.assert_array_equal(T[:3, 3], msg.pose[:3])
        assert all(math.isfinite(v) for v in T.ravel())
    else:
        assert np.isnan(T).all()


if __name__ == "__main__":
    common.fuzz(check)
    sys.exit(0)
