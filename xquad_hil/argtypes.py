"""argparse types the subcommands share: a number in a range, named in one line."""
from __future__ import annotations

import argparse
import math


def number(kind=float, lo: float | None = None, hi: float | None = None, *, lo_open: bool = False):
    """An argparse type: a finite int or float in [lo, hi] ((lo, hi] with lo_open).
    argparse names the option in front of the message."""
    what = "an integer" if kind is int else "a number"
    f = str if kind is int else "{:g}".format
    rng = f"{'>' if lo_open else '>='} {f(lo)}" if lo is not None else ""
    if hi is not None:
        rng = f"between {f(lo)} and {f(hi)}" if lo is not None and not lo_open else \
            (rng + " and " if rng else "") + f"<= {f(hi)}"

    def conv(v: str):
        try:
            x = kind(v)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}{' ' + rng if rng else ''}, got {v!r}") from None
        if kind is float and not math.isfinite(x) or lo is not None and (x <= lo if lo_open else x < lo) \
                or hi is not None and x > hi:
            raise argparse.ArgumentTypeError(f"must be {rng}, got {v!r}")
        return x
    conv.__name__ = what
    return conv
