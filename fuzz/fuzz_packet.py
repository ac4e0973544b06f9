"""Fuzz target: the packet decoder and the server's parser, against each other.

Promises checked for any datagram:

- :func:`robustik.protocol.decode` raises :class:`~robustik.protocol.ProtocolError` or returns a
  message whose re-encoding decodes to the same encoding (and, for the client's messages, which have
  no padding, is the datagram itself);
- :func:`robustik.protocol.parse_datagram` and, for version 2, :func:`~robustik.protocol.parse_datagram_v2`
  (the server's allocation-light path, dispatched on the version byte as the server does) never
  raise, and agree with ``decode``: a header fault exactly when ``decode`` refuses the datagram or
  finds a server's message (or a sync for another number of joints), the same kind, session,
  sequence number and timestamp otherwise, the payload's reason (the pose's of
  :func:`~robustik.protocol.pose_reason`, then the mask's of :func:`~robustik.protocol.mask_reason`;
  a twist's finiteness and frame; a sync's finiteness), for a valid payload the same values (a
  rigid transform of the pose) and for any other nothing written.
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
N = 6  # the server's number of joints (the size of a SYNC)
_KINDS = {
    protocol.Hello: protocol.MessageType.HELLO,
    protocol.Bye: protocol.MessageType.BYE,
    protocol.Command: protocol.MessageType.COMMAND,
    protocol.MaskedCommand: protocol.MessageType.MASKED,
    protocol.Twist: protocol.MessageType.TWIST,
    protocol.Sync: protocol.MessageType.SYNC,
    protocol.Hold: protocol.MessageType.HOLD,
}
_CLIENT = tuple(_KINDS)


def _payload_reason(msg: protocol.Message) -> protocol.Reason:
    """What the server's parser must say of a client message's payload."""
    R = protocol.Reason
    if isinstance(msg, (protocol.Command, protocol.MaskedCommand)):
        reason = protocol.pose_reason(*msg.pose, MAX_POSITION)
        if reason == R.OK and isinstance(msg, protocol.MaskedCommand):
            reason = protocol.mask_reason(*msg.mask)
        return reason
    if isinstance(msg, protocol.Twist):
        if not all(math.isfinite(v) for v in msg.twist):
            return R.NONFINITE
        return R.BAD_FRAME if msg.frame >= len(protocol.FRAMES) else R.OK
    if isinstance(msg, protocol.Sync):
        return R.OK if np.all(np.isfinite(msg.q)) else R.NONFINITE
    return R.OK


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
    nbytes = min(len(data), 2048)
    inputs = protocol.CommandInputs(N)
    for a in (inputs.T, inputs.mask, inputs.twist, inputs.q):
        a[...] = np.nan
    inputs.frame = -1
    if nbytes > 4 and data[4] == protocol.LATEST_VERSION:  # as the server dispatches
        kind, reason, session, seq, ts = protocol.parse_datagram_v2(buf, nbytes, inputs, MAX_POSITION)
    else:
        kind, reason, session, seq, ts = protocol.parse_datagram(buf, nbytes, inputs.T, MAX_POSITION)
    untouched = all(np.isnan(a).all() for a in (inputs.T, inputs.mask, inputs.twist, inputs.q))
    untouched = untouched and inputs.frame == -1
    if (
        not isinstance(msg, _CLIENT)
        or len(data) > 2048
        or (isinstance(msg, protocol.Sync) and msg.q.size != N)
    ):
        assert protocol.Reason.BAD_SIZE <= reason <= protocol.Reason.BAD_HEADER, (reason, msg)
        assert untouched
        return
    assert kind == _KINDS[type(msg)]
    assert (session, ts) == (msg.session, msg.timestamp_ns)
    if isinstance(msg, (protocol.Hello, protocol.Bye)):
        assert reason == protocol.Reason.OK and seq == 0
        assert untouched
        return
    assert seq == msg.seq
    assert reason == _payload_reason(msg), (reason, msg)
    if reason != protocol.Reason.OK:
        assert untouched
        return
    if isinstance(msg, (protocol.Command, protocol.MaskedCommand)):
        validate_pose(inputs.T)  # raises InvalidInput if the matrix is not a rigid transform
        np.testing.assert_array_equal(inputs.T[:3, 3], msg.pose[:3])
        assert all(math.isfinite(v) for v in inputs.T.ravel())
        if isinstance(msg, protocol.MaskedCommand):
            np.testing.assert_array_equal(inputs.mask, msg.mask)
    elif isinstance(msg, protocol.Twist):
        np.testing.assert_array_equal(inputs.twist, msg.twist)
        assert inputs.frame == msg.frame
    elif isinstance(msg, protocol.Sync):
        np.testing.assert_array_equal(inputs.q, msg.q)
    else:
        assert untouched  # a hold has no payload


if __name__ == "__main__":
    common.fuzz(check)
    sys.exit(0)
