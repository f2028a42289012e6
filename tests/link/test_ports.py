"""Ports put whole frames on the wire: a full socket or pty buffer (EAGAIN, partial
writes) queues the unsent tail and drops only whole frames, each counted."""
import os
import select
import socket
import time
import tty

from pymavlink.dialects.v20 import common as mavlink

from xquad_hil.link import Link
from xquad_hil.link.ports import FdPort, TcpPort, parse_url


def _frames(link: Link, n: int) -> None:
    for k in range(n):
        link.send(mavlink.MAVLink_hil_sensor_message(k, *([0.5] * 9), 1013.0, 0.0, 10.0, 20.0, 0x1FFF, 0))


def _decode(data: bytes) -> tuple[list, int]:
    """Messages and bad frames in a byte stream (strict: every byte must belong to a frame)."""
    mav = mavlink.MAVLink(None)
    mav.robust_parsing = True
    good, bad = [], 0
    for m in mav.parse_buffer(data) or []:
        if isinstance(m, mavlink.MAVLink_bad_data):
            bad += 1
        else:
            good.append(m)
    return good, bad + len(mav.buf) - mav.buf_index


def _drain(port, read_peer, deadline_s: float = 10.0) -> bytes:
    """Read the peer while the port pushes its queued tail, until the port's queue is empty
    and every byte it handed to the kernel (`tx_bytes`) has reached the peer, or the
    deadline passes (on a loaded machine the kernel's buffers can take a while to empty)."""
    out = bytearray()
    end = time.monotonic() + deadline_s
    while time.monotonic() < end:
        port.read()                     # a read flushes the queue
        out += read_peer()
        if not port.tx_queued and len(out) >= port.tx_bytes:
            break
    return bytes(out)


def _check(port, link, got: bytes, n: int) -> None:
    msgs, bad = _decode(got)
    assert bad == 0                                        # not one half frame on the wire
    assert port.tx_dropped > 0                             # the buffer did fill
    assert len(msgs) + port.tx_dropped == n                # every frame arrived whole or was counted
    assert port.tx_bytes == len(got)
    seqs = [m.time_usec for m in msgs]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)


def test_tcp_full_send_buffer_never_splits_a_frame():
    port = TcpPort(parse_url("tcpin://127.0.0.1:0"))
    port.max_pending = 4096
    peer = socket.create_connection(port.listener.getsockname())
    peer.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    for _ in range(100):
        if port.connected:
            break
        select.select([port.listener], [], [], 0.01)
    port.conn.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 4096)
    link = Link(port)
    n = 5000                                               # 5000 x 76 B, far beyond both buffers
    _frames(link, n)
    assert port.tx_queued > 0                              # a tail waits: a partial write happened
    peer.setblocking(False)

    def rd():
        try:
            return peer.recv(65536)
        except BlockingIOError:
            select.select([peer], [], [], 0.005)
            return b""
    got = _drain(port, rd)
    _check(port, link, got, n)
    peer.close()
    port.close()


def test_pty_full_buffer_never_splits_a_frame():
    master, slave = os.openpty()
    tty.setraw(master)
    tty.setraw(slave)
    port = FdPort(parse_url(f"fd://{master}"))
    port.max_pending = 4096
    link = Link(port)
    n = 5000
    _frames(link, n)
    assert port.tx_queued > 0
    os.set_blocking(slave, False)

    def rd():
        try:
            return os.read(slave, 65536)
        except BlockingIOError:
            select.select([slave], [], [], 0.005)
            return b""
    got = _drain(port, rd)
    _check(port, link, got, n)
    os.close(slave)
    port.close()


def test_tcp_reconnect_does_not_start_with_the_old_tail():
    port = TcpPort(parse_url("tcpin://127.0.0.1:0"))
    port._pending += b"\xfd tail of a frame for a client that left"
    peer = socket.create_connection(port.listener.getsockname())
    for _ in range(100):
        if port.connected:
            break
        select.select([port.listener], [], [], 0.01)
    port._drop()
    assert port.tx_queued == 0
    peer.close()
    port.close()


def test_udp_read_drains_every_datagram_waiting():
    """A side link that brings many datagrams a step (PX4's onboard stream, one message a
    datagram) is read whole at each poll, not one datagram a poll; a stranger's datagrams
    stay out."""
    from xquad_hil.link import open_port
    rx = Link(open_port("udpin://127.0.0.1:0"))
    port = rx.port.local_port
    tx = mavlink.MAVLink(None, 1, 1)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.sendto(mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3).pack(tx), ("127.0.0.1", port))
        assert [m.get_type() for m in rx.poll()] == ["HEARTBEAT"]       # locks onto this peer
        for k in range(40):
            s.sendto(mavlink.MAVLink_attitude_message(k, 0.1, 0.2, 0.3, 0, 0, 0).pack(tx), ("127.0.0.1", port))
            if k % 10 == 0:
                other.sendto(mavlink.MAVLink_attitude_message(999, 0, 0, 0, 0, 0, 0).pack(tx), ("127.0.0.1", port))
        select.select([rx.port.fileno()], [], [], 1.0)
        got = rx.poll()
        assert [m.time_boot_ms for m in got] == list(range(40))
        assert rx.port.foreign_datagrams == 4 and rx.poll() == ()
    finally:
        s.close()
        other.close()
        rx.close()
