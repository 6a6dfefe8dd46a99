"""The paper's ten robot-relevant attributes, as class-to-attribute maps.

For attribute learning (``ParsimoniousMRFClassifier(multilabel=True)``):
each segment gets every attribute of its class, and the model learns them
jointly with no sum-to-one constraint.
"""

import numpy as np

__all__ = ["ATTRIBUTES", "OFFICE_ATTRIBUTES", "HOME_ATTRIBUTES", "attribute_matrix"]

#: The ten attributes of the paper's robotic experiment.
ATTRIBUTES = (
    "wall", "floor", "flat-horizontal-surfaces", "furniture", "fabric", "heavy",
    "seating-areas", "small-objects", "table-top-objects", "electronics",
)

_TABLE = {
    "tableTop": ("flat-horizontal-surfaces", "furniture", "heavy"),
    "tableDrawer": ("furniture", "heavy"),
    "tableLeg": ("furniture", "heavy"),
    "chairBackRest": ("furniture",),
    "chairBase": ("furniture", "seating-areas"),
    "wall": ("wall", "heavy"),
    "floor": ("floor", "flat-horizontal-surfaces"),
    "book": ("small-objects", "table-top-objects"),
}

#: Attributes of the paper's 17 office classes.
OFFICE_ATTRIBUTES = dict(_TABLE, **{
    "chairBack": ("furniture",),
    "monitor": ("electronics", "table-top-objects"),
    "printerFront": ("electronics", "heavy"),
    "printerSide": ("electronics", "heavy"),
    "keyboard": ("electronics", "small-objects", "table-top-objects"),
    "cpuTop": ("electronics", "heavy", "flat-horizontal-surfaces"),
    "cpuFront": ("electronics", "heavy"),
    "cpuSide": ("electronics", "heavy"),
    "paper": ("small-objects", "table-top-objects"),
})

#: Attributes of the paper's 17 home classes (``laptopScreen`` is the Cornell
#: data's name for ``laptop``).
HOME_ATTRIBUTES = dict(_TABLE, **{
    "sofaBase": ("furniture", "fabric", "heavy", "seating-areas"),
    "sofaArm": ("furniture", "fabric", "heavy"),
    "sofaBackRest": ("furniture", "fabric", "heavy"),
    "bed": ("furniture", "fabric", "heavy"),
    "bedSide": ("furniture", "heavy"),
    "quilt": ("fabric",),
    "pillow": ("fabric", "small-objects"),
    "shelfRack": ("furniture", "flat-horizontal-surfaces", "heavy"),
    "laptop": ("electronics", "small-objects", "table-top-objects"),
    "laptopScreen": ("electronics", "small-objects", "table-top-objects"),
})


def attribute_matrix(labels, kind="home", attributes=ATTRIBUTES):
    """0/1 matrix ``(n_segments, n_attributes)`` of the attributes of each class.

    Parameters
    ----------
    labels : array-like of str
        Class names of the segments.
    kind : {"home", "office"} or dict
        Which map to use, or a dict of class name to attribute names.
    attributes : sequence of str, default=ATTRIBUTES
        Column order.

    Examples
    --------
    >>> from sklearn_scenecrf.crf import attribute_matrix
    >>> attribute_matrix(["pillow"], "home")[0].nonzero()[0].tolist()
    [4, 7]
    """
    table = kind if isinstance(kind, dict) else {
        "home": HOME_ATTRIBUTES, "office": OFFICE_ATTRIBUTES}.get(kind)
    if table is None:
        raise ValueError(f"kind must be 'home', 'office' or a dict, got {kind!r}")
    col = {a: i for i, a in enumerate(attributes)}
    labels = np.asarray(labels).astype(str)
    out = np.zeros((len(labels), len(attributes)), dtype=np.int8)
    for r, lab in enumerate(labels):
        if lab not in table:
            raise ValueError(f"class {lab!r} has no attributes in the {kind} map")
        for a in table[lab]:
            out[r, col[a]] = 1
    return out
