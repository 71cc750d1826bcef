"""Numbers and counts in sentences: a count with its noun, a number beside a bound with the
decimals that put it on its side of it."""

from __future__ import annotations

__all__ = ["beside", "count"]


def count(n: int, noun: str) -> str:
    """``n`` and ``noun``, plural unless ``n`` is 1 ("1 pair", "18 pairs")."""
    return f"{n} {noun}{'' if n == 1 else 's'}"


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
