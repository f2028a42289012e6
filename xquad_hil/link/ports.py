"""Byte ports: serial (pyserial), UDP, TCP and raw file descriptors (pty masters).

URLs in the MAVSDK style:
  serial:///dev/ttyACM0:921600   udpin://127.0.0.1:14560   udpout://HOST:PORT
  tcpin://127.0.0.1:4560         tcpout://HOST:PORT        fd://N (an open fd, e.g. a pty master)
A port only moves bytes: `read()` never blocks and returns b"" when nothing is
waiting; `write()` never raises for a peer that went away (it counts a drop).
A write is one whole frame: on a stream (TCP, pty, serial) the part the kernel
does not take now (EAGAIN, a partial write) waits in a bounded queue and goes
out first on the next write or read, so the wire never carries half a frame;
a frame that does not fit in the queue is dropped whole and counted.
Listeners bind to the host given; a bare `udpin://:14560` means 127.0.0.1.
"""
from __future__ import annotations

import errno
import os
import socket
from dataclasses import dataclass

from ..errors import UserError


class LinkError(UserError):
    """A port that cannot be opened; the message is one line a person can act on."""


@dataclass(frozen=True)
class Url:
    scheme: str
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0
    fd: int = -1

    def __str__(self) -> str:
        if self.scheme == "serial":
            return f"serial://{self.device}:{self.baud}"
        if self.scheme == "fd":
            return f"fd://{self.fd}"
        return f"{self.scheme}://{self.host}:{self.port}"


SCHEMES = ("serial", "udpin", "udpout", "tcpin", "tcpout", "fd")


def parse_url(url: str) -> Url:
    if "://" not in url:
        raise LinkError(f"{url!r}: expected a link URL like udpin://127.0.0.1:14560, "
                        f"tcpin://127.0.0.1:4560 or serial:///dev/ttyACM0:921600")
    scheme, rest = url.split("://", 1)
    if scheme not in SCHEMES:
        raise LinkError(f"{url!r}: unknown scheme {scheme!r} (use one of {', '.join(SCHEMES)})")
    if scheme == "fd":
        return Url("fd", fd=int(rest))
    if scheme == "serial":
        dev, _, baud = rest.rpartition(":")
        if not dev:
            dev, baud = rest, "921600"
        if not baud.isdigit():
            raise LinkError(f"{url!r}: baud rate must be a number")
        return Url("serial", device=dev, baud=int(baud))
    host, _, port = rest.rpartition(":")
    if not port.isdigit():
        raise LinkError(f"{url!r}: expected HOST:PORT")
    if not host:
        if scheme.endswith("out"):
            raise LinkError(f"{url!r}: {scheme} needs a host")
        host = "127.0.0.1"
    return Url(scheme, host=host, port=int(port))


class Port:
    """Base: a non-blocking byte pipe. Subclasses set self.fd-like `fileno()`.

    tx_bytes: bytes the kernel took; tx_dropped: whole frames not sent."""
    url: Url
    capacity_bytes_s: float = float("inf")
    max_pending: int = 1 << 18          # bytes queued behind a full stream before frames are dropped

    def __init__(self):
        self.rx_bytes = self.tx_bytes = self.tx_dropped = 0
        self._pending = bytearray()     # the unsent tail of frames already started on the wire

    # -- stream ports: whole frames only -------------------------------------------------------
    def _send(self, data) -> int:
        """Write what the kernel takes now; returns the count (0 for EAGAIN); OSError when the
        peer is gone. Stream ports implement it and use `_write_frame`."""
        raise NotImplementedError

    def _lost(self) -> None:
        """The stream broke: the queued tail belongs to a connection that is gone."""
        self._pending.clear()

    def _flush_pending(self) -> bool | None:
        """Push the queued tail; True when nothing is left queued, None when the stream broke."""
        p = self._pending
        while p:
            try:
                n = self._send(p)
            except (BlockingIOError, InterruptedError):
                return False
            except OSError:
                self._lost()
                return None
            if n <= 0:
                return False
            self.tx_bytes += n
            del p[:n]
        return True

    def _write_frame(self, data) -> None:
        ok = self._flush_pending() if self._pending else True
        if ok is None:
            self.tx_dropped += 1
            return
        if not ok:
            if len(self._pending) + len(data) > self.max_pending:
                self.tx_dropped += 1           # whole frame: never a part of it
            else:
                self._pending += data
            return
        try:
            n = self._send(data)
        except (BlockingIOError, InterruptedError):
            n = 0
        except OSError:
            self._lost()
            self.tx_dropped += 1
            return
        self.tx_bytes += n
        if n < len(data):
            if n == 0 and len(data) > self.max_pending:
                self.tx_dropped += 1
            else:
                self._pending += memoryview(data)[n:]

    @property
    def tx_queued(self) -> int:
        return len(self._pending)

    def fileno(self) -> int:
        raise NotImplementedError

    def read(self) -> bytes:
        raise NotImplementedError

    def write(self, data: bytes) -> None:
        raise NotImplementedError

    @property
    def connected(self) -> bool:
        return True

    def close(self) -> None:
        pass


MAX_DATAGRAMS = 64       # read at most this many datagrams in one go (a flood cannot hold the loop)


class UdpPort(Port):
    """udpin: bind and answer the first peer heard from (then locked to it).
    udpout: send to a fixed peer, from an ephemeral local port."""

    def __init__(self, url: Url):
        super().__init__()
        self.url = url
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.peer = None
        self.foreign_datagrams = 0
        try:
            if url.scheme == "udpin":
                self.sock.bind((url.host, url.port))
            else:
                self.peer = (socket.gethostbyname(url.host), url.port)
                self.sock.connect(self.peer)
        except OSError as e:
            raise LinkError(f"{url}: {e.strerror}") from None
        self.sock.setblocking(False)

    def fileno(self):
        return self.sock.fileno()

    @property
    def local_port(self) -> int:
        return self.sock.getsockname()[1]

    def read(self) -> bytes:
        """Every datagram waiting (at most MAX_DATAGRAMS), joined; b"" when none. The parser
        reads a link as one byte stream either way, so a link that brings many small
        datagrams a step (PX4's onboard stream) is drained at every read, not one a read."""
        chunks = []
        for _ in range(MAX_DATAGRAMS):
            try:
                data, addr = self.sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:          # e.g. ICMP port unreachable on a connected udpout
                break
            if self.url.scheme == "udpin":
                if self.peer is None:
                    self.peer = addr
                elif addr != self.peer:
                    self.foreign_datagrams += 1
                    continue
            self.rx_bytes += len(data)
            chunks.append(data)
        return b"".join(chunks)             # one datagram: that same object, no copy

    def datagrams(self) -> list:
        """Every datagram waiting (at most MAX_DATAGRAMS) as (bytes, sender), from any sender:
        for a wire that is one message a datagram and picks its peer itself (ArduPilot's JSON)."""
        out = []
        for _ in range(MAX_DATAGRAMS):
            try:
                data, addr = self.sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError, OSError):
                break
            self.rx_bytes += len(data)
            out.append((data, addr))
        return out

    def send_to(self, data: bytes, addr) -> None:
        try:
            self.sock.sendto(data, addr)
            self.tx_bytes += len(data)
        except OSError:
            self.tx_dropped += 1

    def write(self, data: bytes) -> None:
        try:
            if self.url.scheme == "udpin":
                if self.peer is None:
                    self.tx_dropped += 1
                    return
                self.sock.sendto(data, self.peer)
            else:
                self.sock.send(data)
            self.tx_bytes += len(data)
        except OSError:
            self.tx_dropped += 1

    @property
    def connected(self) -> bool:
        return self.peer is not None

    def close(self):
        self.sock.close()


class TcpPort(Port):
    """tcpin: listen and accept one client at a time; a client that leaves is
    replaced by the next one (PX4 restarting). tcpout: connect, reconnecting
    when the server goes away."""

    def __init__(self, url: Url):
        super().__init__()
        self.url = url
        self.conn: socket.socket | None = None
        self.listener: socket.socket | None = None
        self.accepts = 0
        self.disconnects = 0
        if url.scheme == "tcpin":
            s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                s.bind((url.host, url.port))
            except OSError as e:
                raise LinkError(f"{url}: {e.strerror} (another simulator running?)") from None
            s.listen(1)
            s.setblocking(False)
            self.listener = s
        else:
            self._connect()

    @property
    def local_port(self) -> int:
        """The port this end has: the listener's (tcpin), else the connection's (0: none yet)."""
        s = self.listener or self.conn
        return s.getsockname()[1] if s is not None else 0

    def _connect(self) -> None:
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        try:
            s.connect((self.url.host, self.url.port))
        except OSError:
            s.close()
            return
        self._adopt(s)

    def _adopt(self, s: socket.socket) -> None:
        s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        s.setblocking(False)
        self.conn = s
        self.accepts += 1

    def _poll_connection(self) -> None:
        if self.conn is not None:
            return
        if self.listener is not None:
            try:
                s, _ = self.listener.accept()
            except (BlockingIOError, InterruptedError):
                return
            self._adopt(s)
        else:
            self._connect()

    def fileno(self):
        self._poll_connection()
        return self.conn.fileno() if self.conn is not None else self.listener.fileno() \
            if self.listener is not None else -1

    def _drop(self) -> None:
        self._pending.clear()             # a new client must not start with the old one's tail
        if self.conn is not None:
            self.conn.close()
            self.conn = None
            self.disconnects += 1

    _lost = _drop

    def _send(self, data) -> int:
        return self.conn.send(data)

    def read(self) -> bytes:
        self._poll_connection()
        if self.conn is None:
            return b""
        if self._pending:
            self._flush_pending()
            if self.conn is None:
                return b""
        try:
            data = self.conn.recv(65536)
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError:
            self._drop()
            return b""
        if not data:
            self._drop()
            return b""
        self.rx_bytes += len(data)
        return data

    def write(self, data: bytes) -> None:
        if self.conn is None:
            self._poll_connection()
            if self.conn is None:
                self.tx_dropped += 1
                return
        self._write_frame(data)

    @property
    def connected(self) -> bool:
        self._poll_connection()
        return self.conn is not None

    def close(self):
        self._drop()
        if self.listener is not None:
            self.listener.close()


class FdPort(Port):
    """An already open file descriptor (the master side of a pty pair)."""

    def __init__(self, url: Url):
        super().__init__()
        self.url = url
        self.fd = url.fd
        os.set_blocking(self.fd, False)

    def fileno(self):
        return self.fd

    def _send(self, data) -> int:
        return os.write(self.fd, data)

    def read(self) -> bytes:
        if self._pending:
            self._flush_pending()
        try:
            data = os.read(self.fd, 65536)
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError as e:
            if e.errno == errno.EIO:     # slave side closed
                return b""
            raise
        self.rx_bytes += len(data)
        return data

    def write(self, data: bytes) -> None:
        self._write_frame(data)

    def close(self):
        try:
            os.close(self.fd)
        except OSError:
            pass


class SerialPort(Port):
    """A serial device through pyserial; reopened when it vanishes and comes back."""

    def __init__(self, url: Url):
        super().__init__()
        import serial  # pyserial: imported only for serial links
        self._serial_mod = serial
        self.url = url
        self.capacity_bytes_s = url.baud / 10.0      # 8N1: 10 bits a byte
        self.ser = None
        self.reopens = 0
        self.lost = False
        self._next_try = 0.0
        self._open(first=True)

    def _open(self, first: bool = False) -> None:
        try:
            self.ser = self._serial_mod.Serial(self.url.device, self.url.baud, timeout=0,
                                               write_timeout=0, exclusive=True)
        except (self._serial_mod.SerialException, OSError) as e:
            self.ser = None
            if first:
                msg = str(e).splitlines()[0]
                hint = " (busy: another program has it open?)" if "busy" in msg.lower() or \
                    "lock" in msg.lower() else ""
                raise LinkError(f"{self.url}: cannot open: {msg}{hint}") from None
            return
        if not first:
            self.reopens += 1
        self.lost = False

    def _lose(self) -> None:
        self._pending.clear()
        try:
            self.ser.close()
        except Exception:
            pass
        self.ser = None
        self.lost = True

    def _retry(self) -> None:
        """Try to reopen a vanished device, at most twice a second."""
        import time
        now = time.monotonic()
        if now >= self._next_try:
            self._next_try = now + 0.5
            self._open()

    def fileno(self):
        if self.ser is None:
            self._retry()
        return self.ser.fileno() if self.ser is not None else -1

    def read(self) -> bytes:
        if self.ser is None:
            self._retry()
            if self.ser is None:
                return b""
        if self._pending:
            self._flush_pending()
            if self.ser is None:
                return b""
        try:
            n = self.ser.in_waiting
            data = self.ser.read(n or 1)
        except (self._serial_mod.SerialException, OSError, TypeError):
            self._lose()
            return b""
        self.rx_bytes += len(data)
        return data

    def _send(self, data) -> int:
        try:
            return self.ser.write(bytes(data)) or 0    # non-blocking: the count the driver took
        except self._serial_mod.SerialTimeoutException:
            return 0
        except self._serial_mod.SerialException as e:
            raise OSError(str(e)) from None

    _lost = _lose

    def write(self, data: bytes) -> None:
        if self.ser is None:
            self.tx_dropped += 1
            return
        self._write_frame(data)

    @property
    def connected(self) -> bool:
        return self.ser is not None

    def close(self):
        if self.ser is not None:
            self.ser.close()


def open_port(url: str | Url) -> Port:
    u = parse_url(url) if isinstance(url, str) else url
    if u.scheme in ("udpin", "udpout"):
        return UdpPort(u)
    if u.scheme in ("tcpin", "tcpout"):
        return TcpPort(u)
    if u.scheme == "fd":
        return FdPort(u)
    return SerialPort(u)
