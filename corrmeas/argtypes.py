"""argparse value types shared by every command's parser: a bad value is refused with a
one-line message that names the option (exit 2)."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable


def _number(name: str, text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{name} must be a number, got {text!r}") from None


def positive(name: str) -> Callable[[str], float]:
    """argparse type: a finite number > 0 (the error names the option)."""
    def parse(text: str) -> float:
        v = _number(name, text)
        if not math.isfinite(v) or v <= 0:
            raise argparse.ArgumentTypeError(f"{name} must be > 0, got {text!r}")
        return v

    return parse


def non_negative(name: str) -> Callable[[str], float]:
    """argparse type: a finite number >= 0 (the error names the option)."""
    def parse(text: str) -> float:
        v = _number(name, text)
        if not math.isfinite(v) or v < 0:
            raise argparse.ArgumentTypeError(f"{name} must be >= 0, got {text!r}")
        return v

    return parse
