"""Argument types shared by the test-equipment tools (``tools/fix_sender.py``,
``tools/mocap_sender.py``, ``tools/lossy_relay.py``); standard library only."""
from __future__ import annotations

import argparse


def ms_range(text: str) -> tuple[float, float]:
    """``LO-HI`` (or one value) in milliseconds, as seconds; ``0 <= LO <= HI``.

    >>> ms_range("40-60"), ms_range("15")
    ((0.04, 0.06), (0.015, 0.015))
    >>> ms_range("60-40")
    Traceback (most recent call last):
    argparse.ArgumentTypeError: expected 0 <= LO <= HI milliseconds, got '60-40'
    """
    lo, _, hi = text.partition("-")
    try:
        a, b = float(lo), float(hi or lo)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LO-HI milliseconds, got {text!r}") from None
    if not 0 <= a <= b:
        raise argparse.ArgumentTypeError(f"expected 0 <= LO <= HI milliseconds, got {text!r}")
    return a / 1000.0, b / 1000.0
