"""A MAVLink link over one port: parse every incoming byte once, return every
message, pack and send. A tap (the tlog writer) sees both directions.

pymavlink does the framing (MAVLink 2, robust parsing: bad bytes become
counted drops, the frames around them still decode); on an unsigned link the
controller's HIL_ACTUATOR_CONTROLS of each step is decoded by `fastpath`, with the
same result.
"""
from __future__ import annotations

import select
import time
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from ..errors import UserError
from .fastpath import take_actuators
from .ports import Port

BAD_DATA = mavlink.MAVLink_bad_data
# A frame with an id outside the dialect cannot be CRC-checked (no CRC_EXTRA): treated as bad,
# so a false start in noise does not swallow the valid frames after it.
UNKNOWN = mavlink.MAVLink_unknown
NOTHING: tuple = ()           # what an idle poll returns (no list built per empty read)


class _Out:
    """File-like sink pymavlink writes packed frames to."""

    def __init__(self, link: "Link"):
        self.link = link

    def write(self, buf) -> None:
        link = self.link
        link.port.write(buf)
        link.tx_msgs += 1
        if link.tap is not None:
            link.tap.frame(bytes(buf))


class Link:
    """Messages over a port. `poll()` returns every message now waiting (never blocks)."""

    def __init__(self, port: Port, system_id: int = 1, component_id: int = 1, *,
                 signing_key: bytes | None = None, signing_unix_s: float | None = None, fast: bool = True):
        """fast=False: pymavlink decodes every frame (the reference `fastpath` is tested against);
        a signing link always does."""
        self.port = port
        self.fast = fast and signing_key is None
        self.tap = None               # .frame(bytes) / .frames([bytes]) for every frame, both ways (tlog)
        self.mav = mavlink.MAVLink(_Out(self), srcSystem=system_id, srcComponent=component_id)
        self.mav.robust_parsing = True
        self.send = self.mav.send     # hot path: pack and write, no extra call frame
        self.rx_msgs = self.tx_msgs = self.bad_frames = self.bad_signatures = 0
        if signing_key is not None:
            if signing_unix_s is None:
                raise ValueError("signing needs the wall-clock time (signing_unix_s) for its timestamps")
            # MAVLink 2 signing: outgoing frames signed, incoming unsigned or wrongly signed
            # frames rejected (counted in bad_signatures).
            self.mav.signing.secret_key = signing_key
            self.mav.signing.link_id = 0
            self.mav.signing.timestamp = int((signing_unix_s - 1420070400) * 1e5)
            self.mav.signing.sign_outgoing = True
            self.mav.signing.allow_unsigned_callback = None

    def poll(self) -> list:
        """Every message now waiting. Bad bytes are dropped and counted; after a frame that
        fails its CRC only its first byte is dropped, so valid frames inside it still decode."""
        data = self.port.read()
        return self._parse(data) if data else NOTHING

    def _parse(self, data: bytes) -> list:
        mav = self.mav
        out: list = []
        if self.fast and not mav.buf:             # nothing of an earlier read waits in pymavlink
            i = take_actuators(data, out)
            if out:
                self.rx_msgs += len(out)
                if self.tap is not None:
                    for m in out:
                        self.tap.frame(m._msgbuf)
                if i == len(data):
                    return out
                data = data[i:]
        while True:
            try:
                m = mav.parse_char(data)
                while m is not None:
                    if isinstance(m, (BAD_DATA, UNKNOWN)):
                        self._bad(m)
                    else:
                        self.rx_msgs += 1
                        if self.tap is not None:
                            self.tap.frame(bytes(m.get_msgbuf()))
                        out.append(m)
                    # pymavlink empties its buffer when it used every byte: nothing left to parse
                    m = mav.parse_char(b"") if mav.buf else None
                return out
            except Exception:    # pymavlink raising on malformed input: drop a byte, rescan
                self.bad_frames += 1
                data = bytes(mav.buf[mav.buf_index + 1:])
                mav.buf, mav.buf_index, mav.expected_length = bytearray(), 0, 0
                if not data:
                    return out


    def _bad(self, m) -> None:
        self.bad_frames += 1
        reason = str(getattr(m, "reason", "unknown message id"))
        if "signature" in reason.lower():
            self.bad_signatures += 1          # a whole, well-formed frame: do not rescan it
            return
        raw = bytes(m.data) if isinstance(m, BAD_DATA) else bytes(m.get_msgbuf())
        if reason == "Bad prefix" or len(raw) < 2:
            return
        mav = self.mav                        # resync: rescan all but the false start byte
        rest = bytes(mav.buf[mav.buf_index:])
        mav.buf = bytearray(raw[1:] + rest)
        mav.buf_index = 0
        mav.expected_length = 0

    def wait(self, timeout_s: float) -> None:
        """Block until the port has bytes or timeout_s passes."""
        fd = self.port.fileno()
        if fd < 0:
            time.sleep(min(timeout_s, 0.01))
            return
        try:
            select.select([fd], [], [], max(0.0, timeout_s))
        except (OSError, ValueError):
            time.sleep(min(timeout_s, 0.01))

    def send(self, msg) -> None:
        """Pack and write one message (bound to pymavlink's send in __init__)."""
        self.mav.send(msg)

    def send_all(self, msgs) -> None:
        """Several messages in one write: one system call (and one wake-up of the peer)
        instead of one per frame, which on a VM costs 25-45 us of CPU each. Packed as
        pymavlink's `send` packs (the same sequence numbers), without its call chain."""
        mav = self.mav
        bufs = []
        for m in msgs:
            bufs.append(m.pack(mav))
            mav.seq = (mav.seq + 1) % 256
        if not bufs:
            return
        self.tx_msgs += len(bufs)
        self.port.write(bufs[0] if len(bufs) == 1 else b"".join(bufs))
        if self.tap is not None:
            self.tap.frames(bufs)

    def send_raw(self, buf: bytes) -> None:
        """An already framed message (forwarded traffic keeps its own ids and signature)."""
        self.port.write(buf)
        self.tx_msgs += 1
        if self.tap is not None:
            self.tap.frame(buf)

    def stats(self) -> dict:
        p = self.port
        return {"rx_msgs": self.rx_msgs, "tx_msgs": self.tx_msgs, "bad_frames": self.bad_frames,
                "bad_signatures": self.bad_signatures,
                "rx_bytes": p.rx_bytes, "tx_bytes": p.tx_bytes, "tx_dropped": p.tx_dropped}

    @property
    def pending(self) -> bool:
        """Bytes already waiting in process (an in-memory port) that `wait` cannot see."""
        return getattr(self.port, "pending", False)

    def close(self) -> None:
        self.port.close()


def load_signing_key(path: Path) -> bytes:
    """A 32-byte key: the file holds 64 hex digits, or a passphrase hashed with SHA-256
    (as MAVProxy's `signing setup` does)."""
    import hashlib
    try:
        text = Path(path).read_text().strip()
    except OSError as e:
        raise UserError(f"{path}: cannot read signing key: {e.strerror}") from None
    except UnicodeDecodeError:
        raise UserError(f"{path}: signing key file is not text (64 hex digits or a passphrase)") from None
    if not text:
        raise UserError(f"{path}: signing key file is empty")
    try:
        if len(text) == 64:
            return bytes.fromhex(text)
    except ValueError:
        pass
    return hashlib.sha256(text.encode()).digest()
