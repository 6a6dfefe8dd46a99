"""argparse argument types shared by the command line and the experiments."""

import argparse

import numpy as np

from ._checks import AXES


def float_above(low, strict, wording):
    """argparse type: a finite float above ``low`` (or at least ``low``)."""
    def parse(text):
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
        if not np.isfinite(v) or not (v > low if strict else v >= low):
            raise argparse.ArgumentTypeError(f"must be {wording}, got {text}")
        return v

    return parse


positive_float = float_above(0.0, True, "a positive number")
nonnegative_float = float_above(0.0, False, "a number >= 0")


def int_at_least(low):
    """argparse type: an integer >= ``low``."""
    def parse(text):
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
        if v < low:
            raise argparse.ArgumentTypeError(f"must be an integer >= {low}, got {text}")
        return v

    return parse


positive_int = int_at_least(1)
nonnegative_int = int_at_least(0)


def up_direction(text):
    """argparse type: ``auto``, an axis name (``z``, ``-y``, ...) or a vector ``X,Y,Z``."""
    if text == "auto" or text in AXES:
        return text
    try:
        v = tuple(float(t) for t in text.split(","))
    except ValueError:
        v = ()
    if len(v) != 3 or not np.all(np.isfinite(v)) or not any(v):
        raise argparse.ArgumentTypeError(
            f"must be auto, an axis ({', '.join(AXES)}) or a non-zero vector X,Y,Z, got "
            f"{text!r}")
    return v
