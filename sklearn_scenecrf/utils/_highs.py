"""A quiet HiGHS instance."""

import os
import sys

import highspy

_BANNER_SHOWN = False


def new_highs():
    """A silent ``highspy.Highs``; the first one prints a banner to fd 1, hidden here."""
    global _BANNER_SHOWN
    if _BANNER_SHOWN:
        h = highspy.Highs()
    else:
        _BANNER_SHOWN = True
        sys.stdout.flush()
        saved = os.dup(1)
        try:
            with open(os.devnull, "w") as null:
                os.dup2(null.fileno(), 1)
                h = highspy.Highs()
        finally:
            os.dup2(saved, 1)
            os.close(saved)
    h.setOptionValue("output_flag", False)
    return h
