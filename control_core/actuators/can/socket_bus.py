"""A python-can bus between two processes: one end of a Unix socket pair, a frame per packet.

python-can's ``virtual`` bus is visible inside one process only. :class:`SocketBus` is a
:class:`can.BusABC` on a connected ``AF_UNIX`` / ``SOCK_SEQPACKET`` socket, so a driver and
an emulated motor in two processes talk as over a wire: each :meth:`~SocketBus.send` is one
packet (:data:`FRAME`: timestamp, arbitration id, flags, length, 8 data bytes), read by the
other end's ``recv`` whole and in order. Only frames cross; nothing is parsed but the
fixed layout.

Timestamps are kept as the sender set them (an adapter's hardware stamp, or the moment
the sender built the frame; a frame without one is stamped with ``time.time()`` as it is
sent), on the host's ``time.time()`` clock, which both processes share. This is what the
``virtual`` bus does with ``preserve_timestamps=True``, so the driver's reply matching
(:mod:`~control_core.actuators.can.link`) works unchanged.

The other end closing (its process ended, even killed) is an error on this end's next
``recv`` or ``send`` (:class:`can.CanOperationError` "the other end of the bus closed"),
as a cable pulled out is to a real adapter.
"""

from __future__ import annotations

import select
import socket
import struct
import time
from typing import Any

import can

__all__ = ["FRAME", "SocketBus", "packet_pair"]

FRAME = struct.Struct("<dIBB8s")
"""One frame: timestamp (s, ``time.time()``), arbitration id, flags, data length, data (padded)."""

_EXTENDED, _REMOTE, _ERROR = 1, 2, 4


def packet_pair() -> tuple[socket.socket, socket.socket]:
    """A connected pair of ``SOCK_SEQPACKET`` sockets (whole messages, in order): the two ends of
    a :class:`SocketBus`, or of any other channel between two processes."""
    return socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)


def pack_frame(msg: can.Message) -> bytes:
    """``msg`` as one packet."""
    flags = (_EXTENDED if msg.is_extended_id else 0) | (_REMOTE if msg.is_remote_frame else 0)
    flags |= _ERROR if msg.is_error_frame else 0
    data = bytes(msg.data or b"")
    stamp = msg.timestamp if msg.timestamp else time.time()
    return FRAME.pack(stamp, msg.arbitration_id, flags, msg.dlc, data.ljust(8, b"\x00")[:8])


def unpack_frame(packet: bytes, channel: str) -> can.Message:
    """The frame of one packet (raises ``can.CanOperationError`` on a packet of another size)."""
    if len(packet) != FRAME.size:
        raise can.CanOperationError(f"socket bus: a packet of {len(packet)} bytes is not a frame")
    stamp, arbitration_id, flags, dlc, data = FRAME.unpack(packet)
    remote = bool(flags & _REMOTE)
    return can.Message(
        timestamp=stamp,
        arbitration_id=arbitration_id,
        is_extended_id=bool(flags & _EXTENDED),
        is_remote_frame=remote,
        is_error_frame=bool(flags & _ERROR),
        dlc=dlc,
        data=b"" if remote else data[: min(dlc, 8)],
        is_rx=True,
        channel=channel,
    )


class SocketBus(can.BusABC):
    """One end of a two-process bus (see the module docstring).

    Args:
        sock: A connected ``SOCK_SEQPACKET`` socket (an end of :func:`packet_pair`); the bus
            owns it and closes it on :meth:`shutdown`.
        channel: A name for the channel, shown in ``channel_info`` and received frames.

    Concurrency: one thread sends and receives, as on any python-can bus.
    """

    def __init__(self, sock: socket.socket, channel: str = "socket", **kwargs: Any) -> None:
        super().__init__(channel=channel, **kwargs)
        sock.setblocking(False)
        self._sock = sock
        self._channel = channel
        self.channel_info = f"socket bus {channel}"

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        try:
            ready, _, _ = select.select([self._sock], [], [], timeout)
            if not ready:
                return None, False
            packet = self._sock.recv(FRAME.size + 1)
        except BlockingIOError:
            return None, False
        except ConnectionResetError:  # closed with frames of ours unread
            raise can.CanOperationError("the other end of the bus closed") from None
        except (OSError, ValueError) as exc:  # ValueError: the socket was closed here
            raise can.CanOperationError(f"socket bus: {exc}") from exc
        if not packet:
            raise can.CanOperationError("the other end of the bus closed")
        return unpack_frame(packet, self._channel), False

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        packet = pack_frame(msg)
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            try:
                self._sock.send(packet)
                return
            except BlockingIOError:
                left = None if deadline is None else deadline - time.monotonic()
                if left is not None and left <= 0:
                    raise can.CanOperationError("socket bus: send timed out (the other end reads no frames)") from None
                select.select([], [self._sock], [], left)
            except (BrokenPipeError, ConnectionResetError):
                raise can.CanOperationError("the other end of the bus closed") from None
            except (OSError, ValueError) as exc:
                raise can.CanOperationError(f"socket bus: {exc}") from exc

    def fileno(self) -> int:
        return self._sock.fileno()

    def shutdown(self) -> None:
        super().shutdown()
        self._sock.close()
