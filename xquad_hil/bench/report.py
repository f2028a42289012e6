"""How bench results print: a value to 4 significant digits, a fit with its 95 % interval."""
from __future__ import annotations

import math


def fmt_num(v) -> str:
    """4 significant digits: 0.8190000000000002 prints as 0.819."""
    if isinstance(v, bool) or not isinstance(v, float):
        return str(v)
    return f"{v:.4g}"


def fmt_pm(value: float, lo: float, hi: float) -> str:
    """value +- half the 95 % interval, the half-width to 2 significant digits and the
    value to the same decimal place: 1.421e-05 +- 2.6e-08 prints as (1.4210 +- 0.0026)e-05."""
    half = (hi - lo) / 2
    if not (math.isfinite(half) and half > 0):
        return fmt_num(float(value))
    e_half = math.floor(math.log10(half))
    big = abs(value) if value else half
    e = math.floor(math.log10(big))
    if -3 <= e < 5:
        dec = max(0, 1 - e_half)
        return f"{value:.{dec}f} ± {half:.{dec}f}"
    dec = max(0, e - e_half + 1)
    return f"({value / 10 ** e:.{dec}f} ± {half / 10 ** e:.{dec}f})e{e:+03d}"
