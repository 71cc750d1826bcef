"""Numbers shown beside a bound: with the decimals that put them on their side of it."""

from __future__ import annotations

__all__ = ["beside"]


def beside(value: float, bound: float, decimals: int = 3, most: int = 6) -> str:
    """``value`` with ``decimals`` to ``most`` decimals, the fewest that show on which side of
    ``bound`` it lies (0.1002, not 0.100, beside 0.10; 45.005, not 45.0, beside 45.0)."""
    d = decimals
    for d in range(decimals, most + 1):
        shown = round(value, d)
        if (shown > bound) == (value > bound) and (shown == bound) == (value == bound) \
                and (shown < bound) == (value < bound):
            break
    return f"{value:.{d}f}"
