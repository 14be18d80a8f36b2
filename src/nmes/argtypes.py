"""argparse value types shared by the command groups: one-line messages naming the rule."""

from __future__ import annotations

import argparse
import math


def int_at_least(minimum: int):
    """An argparse type accepting integers >= ``minimum``."""
    word = {0: "non-negative", 1: "positive"}.get(minimum, f">= {minimum}")

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be a {word} integer (got {text!r})") from None
        if v < minimum:
            raise argparse.ArgumentTypeError(f"must be a {word} integer (got {v})")
        return v

    return parse


def int_range(lo: int, hi: int):
    """An argparse type accepting integers from ``lo`` to ``hi``."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be an integer from {lo} to {hi} "
                                             f"(got {text!r})") from None
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"must be an integer from {lo} to {hi} (got {v})")
        return v

    return parse


nonneg_int = int_at_least(0)
pos_int = int_at_least(1)


def pos_float(unit: str):
    """An argparse type accepting finite numbers > 0 in ``unit``."""

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be a number of {unit} (got {text!r})") from None
        if not (v > 0 and math.isfinite(v)):
            raise argparse.ArgumentTypeError(f"must be a finite number > 0 {unit} (got {v})")
        return v

    return parse
