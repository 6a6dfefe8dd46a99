"""Input checks shared by the data classes and functions."""

import numbers
from numbers import Integral

import numpy as np
from sklearn.utils._param_validation import Interval


def check_int(name, value, low):
    """``value`` as an int; ValueError unless it is an integer (not a bool) >= ``low``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < low:
        raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
    return int(value)


def numeric_float_array(name, value):
    """``value`` as a float array; TypeError for anything numpy would only coerce.

    numpy parses strings and casts booleans and complex numbers without a
    word; a user who passes them has made a mistake we should name.
    """
    try:
        arr = np.asarray(value)
        if arr.dtype.kind == "O":
            arr = arr.astype(float)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be a numeric array: {exc}") from None
    if arr.dtype.kind not in "iuf":
        raise TypeError(f"{name} must be a numeric array, got dtype {arr.dtype}")
    return arr.astype(float, copy=False)


def check_name(name, value):
    """``value``, a str or None; TypeError otherwise (``name`` names the field)."""
    if value is not None and not isinstance(value, str):
        raise TypeError(f"{name} must be a str or None, got {type(value).__name__}")
    return value


def check_metadata(metadata):
    """``metadata`` as a dict (``{}`` for None); TypeError for anything else."""
    if metadata is None:
        return {}
    if not isinstance(metadata, dict):
        raise TypeError(f"metadata must be a dict, got {type(metadata).__name__}")
    return metadata


#: Axis names a direction may take (``up``, ``prior``; the command line's ``--up``).
AXES = {"x": (1.0, 0.0, 0.0), "-x": (-1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0),
        "-y": (0.0, -1.0, 0.0), "z": (0.0, 0.0, 1.0), "-z": (0.0, 0.0, -1.0)}


#: ``_parameter_constraints`` of ``n_jobs``: joblib gives 0 no meaning (scikit-learn
#: refuses it too); -1 is all cores, -2 all but one, ...
N_JOBS = [Interval(Integral, None, -1, closed="right"), Interval(Integral, 1, None, closed="left"),
          None]
