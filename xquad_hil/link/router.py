"""The router: links on one side, nodes on the other (jMAVSim's connection).

A node is anything with `handle(msg, link) -> replies`, where each reply is a
message sent back on `link`, or a `(link, message)` pair for another link; a
`(link, bytes)` pair forwards an already framed message untouched (its own
ids and signature). Nodes with `tick(now_s) -> replies` get a timer call from
the scheduler. Nodes do no I/O and read no clock; the router moves messages,
the scheduler decides when.
"""
from __future__ import annotations

import select
import time
from typing import Iterable, Protocol

from .link import Link


class Node(Protocol):
    def handle(self, msg, link: Link) -> Iterable: ...


class Router:
    def __init__(self):
        self.links: list[Link] = []
        self.routes: dict[int, list] = {}       # id(link) -> nodes that read it
        self.home: dict[int, Link] = {}         # id(node) -> the link its timer replies go to
        self.tickers: list = []

    def attach(self, link: Link, *nodes) -> None:
        """Deliver every message arriving on `link` to each node, in this order."""
        if link not in self.links:
            self.links.append(link)
        self.routes.setdefault(id(link), []).extend(nodes)
        for n in nodes:
            if id(n) not in self.home:
                self.home[id(n)] = link
                if hasattr(n, "tick"):
                    self.tickers.append(n)

    def add_link(self, link: Link) -> None:
        """A link that nodes send to but that has no reader of its own."""
        if link not in self.links:
            self.links.append(link)
            self.routes.setdefault(id(link), [])

    def send(self, link: Link, replies) -> None:
        if all(type(r) is not tuple for r in replies):
            link.send_all(replies)             # the usual case: one write for all of them
            return
        send = link.send
        for r in replies:
            if type(r) is tuple:
                dest, m = r
                if type(m) is bytes:
                    dest.send_raw(m)
                else:
                    dest.send(m)
            else:
                send(r)

    def pump_all(self) -> int:
        """Read every link once and hand each message to that link's nodes, in order;
        returns the messages read."""
        n = 0
        for link in self.links:
            msgs = link.poll()
            if msgs:
                n += len(msgs)
                nodes = self.routes[id(link)]
                for m in msgs:
                    for node in nodes:
                        r = node.handle(m, link)
                        if r:
                            self.send(link, r)
        return n

    def tick(self, now_s: float) -> None:
        for n in self.tickers:
            r = n.tick(now_s)
            if r:
                self.send(self.home[id(n)], r)

    @property
    def pending(self) -> bool:
        """Bytes waiting on an in-memory link (so blocking in the OS would stall)."""
        return any(link.pending for link in self.links)

    def wait(self, timeout_s: float) -> None:
        """Block until any link with a descriptor has bytes, or timeout_s passes."""
        if timeout_s <= 0.0:
            return
        fds = []
        for link in self.links:
            if link.pending:
                return
            f = link.port.fileno()
            if f >= 0:
                fds.append(f)
        if not fds:
            time.sleep(min(timeout_s, 0.01))
            return
        try:
            select.select(fds, [], [], timeout_s)
        except (OSError, ValueError):
            time.sleep(min(timeout_s, 0.01))

    def close(self) -> None:
        errors = []
        for link in self.links:
            try:
                link.close()
            except Exception as e:         # close every link even if one fails
                errors.append(e)
        if errors:
            raise errors[0]
