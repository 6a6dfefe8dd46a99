"""Simulated Kinect scans of procedurally furnished offices and homes.

:func:`make_indoor_scenes` furnishes a random room with box-built furniture
following the contextual regularities of Koppula et al. (2011) -- monitors on
tables with a keyboard in front, CPUs on the floor beside the desk, pillows at
the head of the bed and so on -- and captures it the way the paper's data was
captured: several Kinect views (ray cast with Open3D), noisy depth, an RGB
image per view, merged into one labelled point cloud.

Several classes are made locally alike on purpose (horizontal planes of
tables, chair seats and CPUs; printer and CPU sides; keyboards, books and
paper; pillows and quilts; table legs and chair back bars), with sizes,
heights and colours drawn from shared, overlapping ranges, so that only the
context of a segment tells them apart.
"""

import numpy as np

from ..utils._checks import check_int
from ..utils._voxels import voxel_keys
from ._scene import Scene

__all__ = [
    "make_indoor_scenes",
    "OFFICE_CLASSES",
    "HOME_CLASSES",
    "OFFICE_OBJECT_PARTS",
    "HOME_OBJECT_PARTS",
]

#: The paper's 17 office classes, the labels of ``kind="office"`` scenes.
OFFICE_CLASSES = (
    "wall", "floor", "tableTop", "tableDrawer", "tableLeg", "chairBackRest", "chairBase",
    "chairBack", "monitor", "printerFront", "printerSide", "keyboard", "cpuTop", "cpuFront",
    "cpuSide", "book", "paper",
)
#: The paper's 17 home classes (``laptopScreen`` as the Cornell data names
#: ``laptop``), the labels of ``kind="home"`` scenes.
HOME_CLASSES = (
    "wall", "floor", "tableTop", "tableDrawer", "tableLeg", "chairBackRest", "chairBase",
    "sofaBase", "sofaArm", "sofaBackRest", "bed", "bedSide", "quilt", "pillow", "shelfRack",
    "laptopScreen", "book",
)
#: Office classes that are parts of one object, for ``object_parts=``.
OFFICE_OBJECT_PARTS = [
    ["tableTop", "tableLeg", "tableDrawer"],
    ["chairBackRest", "chairBase", "chairBack"],
    ["printerFront", "printerSide"],
    ["cpuTop", "cpuFront", "cpuSide"],
]
#: Home classes that are parts of one object, for ``object_parts=``.
HOME_OBJECT_PARTS = [
    ["tableTop", "tableLeg", "tableDrawer"],
    ["chairBackRest", "chairBase"],
    ["sofaBase", "sofaArm", "sofaBackRest"],
    ["bed", "bedSide", "quilt", "pillow"],
]

_CLASSES = {"office": OFFICE_CLASSES, "home": HOME_CLASSES}

# Kinect v1 colour/depth camera at full resolution.
_KINECT_SIZE = (640, 480)
_KINECT_F = 525.0
_KINECT_C = (319.5, 239.5)
_MIN_DEPTH, _MAX_DEPTH = 0.4, 6.0

# Shared palettes (RGB in [0, 1]).  Classes that should only be separable by
# context draw from the same palette.
_WOOD = [(0.76, 0.60, 0.42), (0.45, 0.30, 0.18), (0.55, 0.27, 0.17), (0.85, 0.75, 0.60),
         (0.62, 0.45, 0.30)]
_NEUTRAL = [(0.92, 0.92, 0.90), (0.75, 0.75, 0.75), (0.50, 0.50, 0.50), (0.25, 0.25, 0.27),
            (0.08, 0.08, 0.08), (0.85, 0.78, 0.65)]
_FURNITURE = _WOOD + _NEUTRAL
_LEGS = [(0.70, 0.70, 0.72), (0.08, 0.08, 0.08), (0.25, 0.25, 0.27), (0.85, 0.85, 0.87)] + _WOOD
_ELECTRONICS = [(0.08, 0.08, 0.08), (0.25, 0.25, 0.27), (0.50, 0.50, 0.52), (0.72, 0.72, 0.74),
                (0.92, 0.92, 0.90), (0.85, 0.80, 0.68)]
_FABRIC = [(0.15, 0.20, 0.40), (0.60, 0.15, 0.15), (0.85, 0.78, 0.65), (0.55, 0.55, 0.55),
           (0.25, 0.40, 0.25), (0.92, 0.92, 0.90), (0.60, 0.70, 0.85), (0.40, 0.28, 0.20),
           (0.85, 0.60, 0.65), (0.80, 0.65, 0.20)]
_SEAT = _FURNITURE + _FABRIC
_SMALL = [(0.95, 0.95, 0.93), (0.90, 0.88, 0.80), (0.85, 0.78, 0.65), (0.75, 0.75, 0.75),
          (0.50, 0.50, 0.50), (0.08, 0.08, 0.08), (0.25, 0.25, 0.27), (0.15, 0.20, 0.40),
          (0.60, 0.15, 0.15), (0.25, 0.40, 0.25), (0.80, 0.65, 0.20)]
_SCREEN = [(0.20, 0.40, 0.70), (0.90, 0.90, 0.92), (0.30, 0.55, 0.35), (0.65, 0.35, 0.25)]
_WALL = [(0.93, 0.93, 0.90), (0.90, 0.86, 0.76), (0.80, 0.80, 0.80), (0.75, 0.82, 0.88),
         (0.78, 0.86, 0.76), (0.93, 0.88, 0.70)]
_FLOOR = [(0.76, 0.60, 0.42), (0.45, 0.30, 0.18), (0.45, 0.45, 0.47), (0.70, 0.64, 0.55),
          (0.60, 0.60, 0.60), (0.20, 0.25, 0.40)]

# Faces of a box in the order of _FACE_OF_TRIANGLE's codes: +x, -x, +y, -y, +z, -z.
# Objects are built in a local frame whose front faces -y.
_FACES = ("right", "left", "back", "front", "top", "bottom")
_TEMPLATE = None


def _box_template():
    """Unit cube from Open3D centred at 0, and the face code of each triangle."""
    global _TEMPLATE
    if _TEMPLATE is None:
        import open3d as o3d

        mesh = o3d.geometry.TriangleMesh.create_box(1.0, 1.0, 1.0)
        verts = np.asarray(mesh.vertices) - 0.5
        tris = np.asarray(mesh.triangles).astype(np.int64)
        cen = verts[tris].mean(axis=1)
        axis = np.argmax(np.abs(cen), axis=1)
        face = 2 * axis + (cen[np.arange(len(cen)), axis] < 0)
        _TEMPLATE = (verts, tris, face)
    return _TEMPLATE


def _rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


class _Box:
    """An oriented box with a class and a colour per face."""

    __slots__ = ("center", "size", "rot", "labels", "colors")

    def __init__(self, center, size, label, color, rot=None, faces=None, face_colors=None):
        self.center = np.asarray(center, float)
        self.size = np.asarray(size, float)
        self.rot = np.eye(3) if rot is None else np.asarray(rot, float)
        faces = faces or {}
        self.labels = [faces.get(f, label) for f in _FACES]
        self.colors = np.tile(np.asarray(color, float), (6, 1))
        for f, c in (face_colors or {}).items():
            self.colors[_FACES.index(f)] = c

    def moved(self, rot, offset):
        b = object.__new__(_Box)
        b.center = rot @ self.center + offset
        b.size, b.rot = self.size, rot @ self.rot
        b.labels, b.colors = self.labels, self.colors
        return b

    def corners(self):
        signs = np.array([[i, j, k] for i in (-.5, .5) for j in (-.5, .5) for k in (-.5, .5)])
        return self.center + (signs * self.size) @ self.rot.T


def _moved(boxes, yaw=0.0, offset=(0.0, 0.0, 0.0)):
    rot = _rz(yaw)
    offset = np.asarray(offset, float)
    return [b.moved(rot, offset) for b in boxes]


def _extent(boxes):
    """(xmin, xmax, ymin, ymax, zmax) of the boxes."""
    c = np.concatenate([b.corners() for b in boxes])
    return c[:, 0].min(), c[:, 0].max(), c[:, 1].min(), c[:, 1].max(), c[:, 2].max()


def _pick(rng, palette, jitter=0.03):
    c = np.asarray(palette[rng.integers(len(palette))], float)
    return np.clip(c * rng.uniform(0.9, 1.1) + rng.normal(0.0, jitter, 3), 0.02, 0.98)


def _shade(rng, color, amount=0.08):
    return np.clip(color * rng.uniform(1 - amount, 1 + amount), 0.02, 0.98)


# -- furniture, each in its local frame (floor or support surface at z=0) -------------------
def _table(rng, W, D, H, drawer="none"):
    t = rng.uniform(0.02, 0.05)
    top_c = _pick(rng, _FURNITURE)
    leg_c = top_c if rng.random() < 0.5 else _pick(rng, _LEGS)
    s = rng.uniform(0.03, 0.07)
    inset = rng.uniform(0.01, 0.08)
    hl = H - t
    boxes = [_Box((0, 0, H - t / 2), (W, D, t), "tableTop", top_c)]
    ped_side = 0
    if drawer == "pedestal":
        ped_side = rng.choice([-1, 1])
        pw = min(rng.uniform(0.35, 0.45), 0.45 * W)
        boxes.append(_Box((ped_side * (W / 2 - pw / 2 - 0.01), 0.0, hl / 2), (pw, D - 0.06, hl),
                          "tableDrawer", _shade(rng, top_c)))
    elif drawer == "apron":
        inner = W - 2 * (inset + s)
        dw = min(rng.uniform(0.3, 0.6), 0.9 * inner)
        dh = rng.uniform(0.08, 0.14)
        half = max(0.0, (inner - dw) / 2 - 0.005)
        x = rng.uniform(-half, half)
        boxes.append(_Box((x, -D * 0.15 + 0.01, hl - dh / 2), (dw, D * 0.7, dh), "tableDrawer",
                          _shade(rng, top_c)))
    for sx in (-1, 1):
        if sx == ped_side:
            continue
        for sy in (-1, 1):
            boxes.append(_Box((sx * (W / 2 - inset - s / 2), sy * (D / 2 - inset - s / 2), hl / 2),
                              (s, s, hl), "tableLeg", leg_c))
    info = {"W": W, "D": D, "H": H, "pedestal": ped_side, "leg_in": inset + s}
    return boxes, info


def _drawer_unit(rng, W, D, H):
    """Cabinet / nightstand: a top and a body of drawers."""
    t = rng.uniform(0.02, 0.04)
    c = _pick(rng, _FURNITURE)
    return [_Box((0, 0, H - t / 2), (W, D, t), "tableTop", c),
            _Box((0, 0, (H - t) / 2), (W - 0.02, D - 0.02, H - t), "tableDrawer", _shade(rng, c))]


def _chair(rng, kind):
    hs = rng.uniform(0.40, 0.56)
    W, D, ts = rng.uniform(0.38, 0.52), rng.uniform(0.38, 0.50), rng.uniform(0.03, 0.08)
    # office chairs are mostly black or grey, like the electronics around them
    seat_c = _pick(rng, _ELECTRONICS[:4] if kind == "office" and rng.random() < 0.6 else _SEAT)
    frame_c = seat_c if rng.random() < 0.5 else _pick(rng, _LEGS)
    back_c = seat_c if rng.random() < 0.7 else _pick(rng, _SEAT)
    rest_h, rest_gap = rng.uniform(0.2, 0.45), rng.uniform(0.04, 0.3)
    rest_t, rest_w = rng.uniform(0.02, 0.06), W * rng.uniform(0.75, 1.0)
    rest_lo = hs + rest_gap
    rest_top = rest_lo + rest_h
    tilt = rng.uniform(0.0, 0.2)
    boxes = [_Box((0, 0, hs - ts / 2), (W, D, ts), "chairBase", seat_c),
             _Box((0, D / 2 - rest_t / 2, rest_lo + rest_h / 2), (rest_w, rest_t, rest_h),
                  "chairBackRest", back_c, rot=_rx(-tilt))]
    upper = "chairBack" if kind == "office" else "chairBackRest"
    if kind == "office" and rng.random() < 0.5:
        # swivel chair: column and star base under the seat, posts up to the rest
        s = rng.uniform(0.04, 0.07)
        boxes.append(_Box((0, 0, (0.06 + hs - ts) / 2), (s, s, hs - ts - 0.06), "chairBase", frame_c))
        r, phase = rng.uniform(0.25, 0.32), rng.uniform(0, 2 * np.pi)
        for k in range(5):
            a = phase + 2 * np.pi * k / 5
            boxes.append(_Box((r / 2 * np.cos(a), r / 2 * np.sin(a), 0.045), (r, 0.04, 0.05),
                              "chairBase", frame_c, rot=_rz(a)))
        xs = [0.0] if rng.random() < 0.6 else [-rest_w / 3, rest_w / 3]
        ps = rng.uniform(0.025, 0.05)
        for x in xs:
            boxes.append(_Box((x, D / 2 - rest_t - ps / 2, (hs + rest_lo + rest_h / 2) / 2),
                              (ps, ps, rest_lo + rest_h / 2 - hs), upper, frame_c))
    else:
        # four legs; the rear ones run on up to the top of the rest
        s = rng.uniform(0.025, 0.05)
        for sx in (-1, 1):
            x = sx * (W / 2 - s / 2)
            boxes.append(_Box((x, -(D / 2 - s / 2), (hs - ts) / 2), (s, s, hs - ts), "chairBase", frame_c))
            boxes.append(_Box((x, D / 2 - s / 2, (hs - ts) / 2), (s, s, hs - ts),
                              "chairBack" if kind == "office" else "chairBase", frame_c))
            boxes.append(_Box((x, D / 2 - s / 2, (hs + rest_top) / 2), (s, s, rest_top - hs),
                              upper, frame_c))
    return boxes


def _screen_color(rng):
    if rng.random() < 0.6:
        return np.clip(rng.uniform(0.03, 0.12) + rng.normal(0, 0.01, 3), 0.02, 0.98)
    return _pick(rng, _SCREEN, 0.05)


def _monitor(rng):
    pw, ph, pt = rng.uniform(0.35, 0.6), rng.uniform(0.26, 0.42), rng.uniform(0.03, 0.07)
    lift = rng.uniform(0.05, 0.15)
    bw, bd, bt = rng.uniform(0.15, 0.25), rng.uniform(0.12, 0.2), rng.uniform(0.01, 0.02)
    nw, nd = rng.uniform(0.04, 0.08), rng.uniform(0.02, 0.04)
    body = _pick(rng, _ELECTRONICS)
    return [_Box((0, 0, bt / 2), (bw, bd, bt), "monitor", body),
            _Box((0, pt / 2 + nd / 2, (bt + lift + ph / 2) / 2), (nw, nd, lift + ph / 2 - bt),
                 "monitor", body),
            _Box((0, 0, lift + ph / 2), (pw, pt, ph), "monitor", body,
                 face_colors={"front": _screen_color(rng)})]


def _flat(rng, label):
    """Keyboard, book or paper: small flat boxes with overlapping sizes and colours."""
    if label == "keyboard":
        size = (rng.uniform(0.30, 0.48), rng.uniform(0.12, 0.20), rng.uniform(0.015, 0.035))
        pal = _SMALL[3:7] if rng.random() < 0.7 else _SMALL
    elif label == "book":
        size = (rng.uniform(0.18, 0.35), rng.uniform(0.13, 0.28), rng.uniform(0.015, 0.06))
        pal = _SMALL
    else:
        size = (rng.uniform(0.21, 0.32), rng.uniform(0.15, 0.24), rng.uniform(0.003, 0.03))
        pal = _SMALL[:3] if rng.random() < 0.6 else _SMALL
    return [_Box((0, 0, size[2] / 2), size, label, _pick(rng, pal))]


def _cpu(rng):
    w, d, h = rng.uniform(0.16, 0.22), rng.uniform(0.36, 0.50), rng.uniform(0.32, 0.48)
    c = _pick(rng, _ELECTRONICS)
    return [_Box((0, 0, h / 2), (w, d, h), "cpuSide", c,
                 faces={"top": "cpuTop", "front": "cpuFront"},
                 face_colors={"front": _shade(rng, c)})]


def _printer(rng):
    # side faces drawn from the CPU's side-face ranges on purpose
    w, d, h = rng.uniform(0.35, 0.50), rng.uniform(0.33, 0.50), rng.uniform(0.22, 0.45)
    c = _pick(rng, _ELECTRONICS)
    return [_Box((0, 0, h / 2), (w, d, h), "printerSide", c, faces={"front": "printerFront"},
                 face_colors={"front": _shade(rng, c)})]


def _laptop(rng):
    lw, ld, lt = rng.uniform(0.30, 0.38), rng.uniform(0.21, 0.26), rng.uniform(0.018, 0.03)
    sh, st, tilt = rng.uniform(0.19, 0.24), rng.uniform(0.006, 0.012), rng.uniform(0.1, 0.35)
    c = _pick(rng, _ELECTRONICS)
    rot = _rx(-tilt)
    center = np.array([0, ld / 2, lt]) + rot @ np.array([0, -st / 2, sh / 2])
    return [_Box((0, 0, lt / 2), (lw, ld, lt), "laptopScreen", c),
            _Box(center, (lw, st, sh), "laptopScreen", c, rot=rot,
                 face_colors={"front": _screen_color(rng)})]


def _sofa(rng):
    W, D = rng.uniform(1.4, 2.2), rng.uniform(0.8, 1.0)
    hs, aw, ah = rng.uniform(0.38, 0.48), rng.uniform(0.12, 0.25), rng.uniform(0.52, 0.68)
    bd, bh = rng.uniform(0.15, 0.25), rng.uniform(0.75, 0.95)
    c = _pick(rng, _FABRIC)
    arm_c = c if rng.random() < 0.8 else _pick(rng, _FABRIC)
    boxes = [_Box((0, -bd / 2, hs / 2), (W - 2 * aw, D - bd, hs), "sofaBase", c),
             _Box((0, D / 2 - bd / 2, bh / 2), (W - 2 * aw, bd, bh), "sofaBackRest", c)]
    for sx in (-1, 1):
        boxes.append(_Box((sx * (W / 2 - aw / 2), 0, ah / 2), (aw, D, ah), "sofaArm", arm_c))
    return boxes


def _bed(rng):
    """Bed with its head at +y, pillows at the head end, the quilt on top."""
    W, L = rng.uniform(0.9, 1.8), rng.uniform(1.9, 2.15)
    fh, mt = rng.uniform(0.2, 0.35), rng.uniform(0.15, 0.25)
    hh, ht = rng.uniform(0.8, 1.2), rng.uniform(0.04, 0.08)
    # upholstered frames and headboards look like sofa parts
    frame_c = _pick(rng, _FURNITURE if rng.random() < 0.5 else _FABRIC)
    matt_c = _pick(rng, _FABRIC[2:6])
    top = fh + mt
    y_head = L / 2 - ht
    boxes = [_Box((0, -ht / 2, fh / 2), (W, L - ht, fh), "bedSide", frame_c, faces={"top": "bed"}),
             _Box((0, -ht / 2, fh + mt / 2), (W - 0.02, L - ht - 0.04, mt), "bedSide", matt_c,
                  faces={"top": "bed"}),
             _Box((0, y_head + ht / 2, hh / 2), (W, ht, hh), "bed", frame_c)]
    quilt_c = _pick(rng, _FABRIC)
    if rng.random() < 0.65:
        y0, y1 = -L / 2 - 0.02, y_head - rng.uniform(0.3, 0.55)
        qt, qw = rng.uniform(0.03, 0.08), W + rng.uniform(0.02, 0.1)
        boxes.append(_Box((0, (y0 + y1) / 2, top + qt / 2), (qw, y1 - y0, qt), "quilt", quilt_c))
        quilt_end = y1
        if rng.random() < 0.7:
            drop = rng.uniform(0.1, 0.3)
            for sx in (-1, 1):
                boxes.append(_Box((sx * (qw / 2 - 0.01), (y0 + y1) / 2, top + qt - drop / 2),
                                  (0.02, y1 - y0, drop), "quilt", quilt_c))
    else:
        # folded at the foot end: pillow-sized, only its place says quilt
        ql = rng.uniform(0.4, 0.8)
        qt, qw = rng.uniform(0.06, 0.15), W * rng.uniform(0.7, 1.0)
        boxes.append(_Box((0, -L / 2 + 0.05 + ql / 2, top + qt / 2), (qw, ql, qt), "quilt", quilt_c))
        quilt_end = -L / 2 + 0.05 + ql
    n_pillows = 1 if W < 1.3 else (2 if rng.random() < 0.8 else 1)
    n_pillows += rng.random() < 0.15
    for k in range(n_pillows):
        pw, pd, ph = rng.uniform(0.45, 0.7), rng.uniform(0.3, 0.45), rng.uniform(0.08, 0.16)
        pw = min(pw, W / n_pillows - 0.02)
        x = (k + 0.5) * W / n_pillows - W / 2 + rng.normal(0, 0.03)
        y = y_head - pd / 2 - rng.uniform(0.02, 0.1) - (0.25 if k >= 2 else 0.0)
        pc = quilt_c if rng.random() < 0.4 else _pick(rng, _FABRIC)
        # a pillow reaching over the quilt's edge lies on the quilt
        base = top + (qt if y - pd / 2 < quilt_end else 0.0)
        boxes.append(_Box((x, y, base + ph / 2), (pw, pd, ph), "pillow", pc,
                          rot=_rz(rng.normal(0, 0.1))))
    extras = []
    if rng.random() < 0.6:
        for sx in ((-1,), (1,), (-1, 1))[rng.integers(3)]:
            nw, nd, nh = rng.uniform(0.4, 0.55), rng.uniform(0.35, 0.45), rng.uniform(0.45, 0.65)
            pos = (sx * (W / 2 + nw / 2 + rng.uniform(0.03, 0.1)), L / 2 - nd / 2 - rng.uniform(0, 0.05))
            extras.append((_drawer_unit(rng, nw, nd, nh), pos, nw, nd, nh))
    return boxes, extras


def _shelf(rng):
    W, D, H = rng.uniform(0.6, 1.2), rng.uniform(0.25, 0.4), rng.uniform(1.0, 2.0)
    t = rng.uniform(0.015, 0.03)
    c = _pick(rng, _FURNITURE)
    boxes = [_Box((sx * (W / 2 - t / 2), 0, H / 2), (t, D, H), "shelfRack", c) for sx in (-1, 1)]
    if rng.random() < 0.6:
        boxes.append(_Box((0, D / 2 - 0.005, H / 2), (W - 2 * t, 0.01, H), "shelfRack", _shade(rng, c)))
    n_boards = int(rng.integers(3, 6))
    levels = np.linspace(0.05, H - t / 2, n_boards)
    for z in levels:
        boxes.append(_Box((0, 0, z), (W - 2 * t, D, t), "shelfRack", c))
    # rows of upright books on the boards below the top
    for z0, z1 in zip(levels[:-1], levels[1:]):
        if rng.random() > 0.75:
            continue
        gap = z1 - z0 - t
        x = -W / 2 + t + rng.uniform(0.0, 0.2)
        while True:
            bt = rng.uniform(0.015, 0.06)
            if x + bt > W / 2 - t - 0.01:
                break
            bh = rng.uniform(0.16, max(0.17, min(0.32, gap - 0.02)))
            bh = min(bh, gap - 0.01)
            bd = rng.uniform(0.13, max(0.14, min(0.25, D - 0.02)))
            boxes.append(_Box((x + bt / 2, -D / 2 + bd / 2 + 0.01, z0 + t / 2 + bh / 2), (bt, bd, bh),
                              "book", _pick(rng, _SMALL)))
            x += bt + (rng.uniform(0.05, 0.3) if rng.random() < 0.1 else 0.002)
    return boxes


# -- layout ----------------------------------------------------------------------------
class _Surface:
    """Free-space bookkeeping on a rectangular top centred at the origin."""

    def __init__(self, W, D, z):
        self.W, self.D, self.z = W, D, z
        self.rects = []

    def place(self, rng, boxes, xr=None, yr=None, yaw=None, tries=25, gap=0.02):
        x0, x1, y0, y1, _ = _extent(boxes)
        for _ in range(tries):
            a = rng.normal(0, 0.15) if yaw is None else yaw
            c = np.array([[x0, y0], [x0, y1], [x1, y0], [x1, y1]]) @ _rz(a)[:2, :2].T
            lo, hi = c.min(0), c.max(0)
            xmin, xmax = -self.W / 2 + 0.01 - lo[0], self.W / 2 - 0.01 - hi[0]
            ymin, ymax = -self.D / 2 + 0.01 - lo[1], self.D / 2 - 0.01 - hi[1]
            if xr is not None:
                xmin, xmax = max(xmin, xr[0]), min(xmax, xr[1])
            if yr is not None:
                ymin, ymax = max(ymin, yr[0]), min(ymax, yr[1])
            if xmin > xmax or ymin > ymax:
                continue
            x, y = rng.uniform(xmin, xmax), rng.uniform(ymin, ymax)
            r = (x + lo[0], x + hi[0], y + lo[1], y + hi[1])
            if any(r[0] < q[1] + gap and q[0] < r[1] + gap and r[2] < q[3] + gap and q[2] < r[3] + gap
                   for q in self.rects):
                continue
            self.rects.append(r)
            return _moved(boxes, a, (x, y, self.z)), (x, y)
        return None, None


def _scatter(rng, surface, labels, out):
    """Books and papers at free spots of a surface, sometimes stacked."""
    for label in labels:
        item = _flat(rng, label)
        placed, _ = surface.place(rng, item, yaw=rng.uniform(-np.pi, np.pi) if rng.random() < 0.4 else None)
        if placed is None:
            continue
        out += placed
        if rng.random() < 0.2:
            top = max(b.center[2] + b.size[2] / 2 for b in placed)
            extra = _flat(rng, label)
            cx, cy = placed[0].center[:2]
            out += _moved(extra, rng.normal(0, 0.3), (cx + rng.normal(0, 0.02), cy + rng.normal(0, 0.02), top))


def _chairs_around(rng, kind, info, sides):
    """Chairs facing the table from the given sides ('front', 'back', 'left', 'right')."""
    W, D = info["W"], info["D"]
    boxes = []
    for side in sides:
        ch = _chair(rng, kind)
        cd = 0.45
        pull = rng.uniform(-0.08, 0.35)
        if side in ("front", "back"):
            sy = -1 if side == "front" else 1
            x = rng.uniform(-W / 2 + 0.25, W / 2 - 0.25) if W > 0.5 else 0.0
            pos, yaw = (x, sy * (D / 2 + cd / 2 + pull)), (np.pi if sy < 0 else 0.0)
        else:
            sx = -1 if side == "left" else 1
            pos, yaw = (sx * (W / 2 + cd / 2 + pull), rng.uniform(-D / 4, D / 4)), -sx * np.pi / 2
        boxes += _moved(ch, yaw + rng.normal(0, 0.25), (*pos, 0.0))
    return boxes


def _chair_facing(rng, kind, info, x):
    D = info["D"]
    pull = rng.uniform(-0.08, 0.35)
    return _moved(_chair(rng, kind), np.pi + rng.normal(0, 0.25), (x + rng.normal(0, 0.08), -D / 2 - 0.225 - pull, 0.0))


class _Room:
    def __init__(self, rng):
        self.Lx, self.Ly = rng.uniform(3.0, 6.0), rng.uniform(3.0, 6.0)
        self.Hz = rng.uniform(2.5, 3.0)
        self.occupied = []   # world xy AABBs of placed groups
        self.boxes = []

    def place(self, rng, boxes, against_wall, tries=60, gap=0.1):
        """Put a group (local frame, back at +y) against a wall or free; False if it does not fit."""
        x0, x1, y0, y1, _ = _extent(boxes)
        corners = np.array([[x0, y0], [x0, y1], [x1, y0], [x1, y1]])
        for _ in range(tries):
            if against_wall:
                # local +y (the back) towards walls y=0, x=Lx, y=Ly, x=0
                k = rng.integers(4)
                yaw = (np.pi, -np.pi / 2, 0.0, np.pi / 2)[k] + rng.normal(0, 0.03)
            elif rng.random() < 0.6:
                yaw = rng.integers(4) * np.pi / 2 + rng.normal(0, 0.1)
            else:
                yaw = rng.uniform(-np.pi, np.pi)
            c = corners @ _rz(yaw)[:2, :2].T
            lo, hi = c.min(0), c.max(0)
            xmin, xmax = 0.02 - lo[0], self.Lx - 0.02 - hi[0]
            ymin, ymax = 0.02 - lo[1], self.Ly - 0.02 - hi[1]
            if xmin > xmax or ymin > ymax:
                continue
            x, y = rng.uniform(xmin, xmax), rng.uniform(ymin, ymax)
            if against_wall:
                d = rng.uniform(0.0, 0.06)
                x, y = ((x, ymin + d), (xmax - d, y), (x, ymax - d), (xmin + d, y))[k]
            r = (x + lo[0], x + hi[0], y + lo[1], y + hi[1])
            if any(r[0] < q[1] + gap and q[0] < r[1] + gap and r[2] < q[3] + gap and q[2] < r[3] + gap
                   for q in self.occupied):
                continue
            self.occupied.append(r)
            self.boxes += _moved(boxes, yaw, (x, y, 0.0))
            return True
        return False

    def shell(self, rng):
        wall_c, floor_c = _pick(rng, _WALL, 0.02), _pick(rng, _FLOOR, 0.02)
        Lx, Ly, Hz, t = self.Lx, self.Ly, self.Hz, 0.1
        walls = [((Lx / 2, -t / 2), (Lx + 2 * t, t)), ((Lx / 2, Ly + t / 2), (Lx + 2 * t, t)),
                 ((-t / 2, Ly / 2), (t, Ly + 2 * t)), ((Lx + t / 2, Ly / 2), (t, Ly + 2 * t))]
        accent = rng.integers(4) if rng.random() < 0.2 else -1
        out = [_Box((Lx / 2, Ly / 2, -t / 2), (Lx + 2 * t, Ly + 2 * t, t), "floor", floor_c)]
        for i, ((cx, cy), (sx, sy)) in enumerate(walls):
            c = _pick(rng, _WALL, 0.02) if i == accent else wall_c
            out.append(_Box((cx, cy, Hz / 2), (sx, sy, Hz), "wall", c))
        return out


def _paper_on(rng, placed):
    """A sheet or stack of paper lying on top of the placed item."""
    ptop = _extent(placed)[4]
    cx, cy = placed[0].center[:2]
    return _moved(_flat(rng, "paper"), rng.normal(0, 0.2),
                  (cx + rng.normal(0, 0.03), cy + rng.normal(0, 0.03), ptop))


def _office(rng, room):
    n_tables = int(rng.integers(1, 4))
    want_printer = rng.random() < 0.85
    for i in range(n_tables):
        workstation = i == 0 or rng.random() < 0.6
        small = not workstation and rng.random() < 0.4
        if workstation:
            W, D, H = rng.uniform(1.0, 1.8), rng.uniform(0.6, 0.85), rng.uniform(0.6, 0.8)
        elif small:
            # side tables: tops of chair-seat size and height
            W, D, H = rng.uniform(0.45, 0.7), rng.uniform(0.45, 0.7), rng.uniform(0.45, 0.7)
        else:
            W, D, H = rng.uniform(0.9, 2.2), rng.uniform(0.7, 1.2), rng.uniform(0.62, 0.78)
        drawer = rng.choice(["none", "apron", "pedestal"], p=[0.4, 0.3, 0.3]) if not small else "none"
        group, info = _table(rng, W, D, H, drawer)
        top = _Surface(W, D, H)
        n_chairs = 0
        if workstation:
            n_mon = 1 if W < 1.3 or rng.random() < 0.7 else 2
            for m in range(n_mon):
                mon = _monitor(rng)
                md = _extent(mon)[3]
                xr = None if n_mon == 1 else ((-W / 2, -0.05) if m == 0 else (0.05, W / 2))
                placed, at = top.place(rng, mon, xr=xr, yr=(D / 2 - md - 0.17, D / 2 - md - 0.02))
                if placed is None:
                    continue
                mx, my = at
                group += placed
                if rng.random() < 0.9:
                    kb = _flat(rng, "keyboard")
                    placed, _ = top.place(rng, kb, xr=(mx - 0.06, mx + 0.06), yr=(my - 0.42, my - 0.2),
                                          yaw=rng.normal(0, 0.1))
                    group += placed or []
                group += _chair_facing(rng, "office", info, mx)
                n_chairs += 1
                if rng.random() < 0.85:
                    cpu = _cpu(rng)
                    end = np.sign(mx) if mx != 0 else rng.choice([-1, 1])
                    cw = _extent(cpu)[1]
                    placed = None
                    if rng.random() < 0.3:
                        # on the desk beside its monitor
                        xr = (mx + 0.2, W / 2) if end > 0 else (-W / 2, mx - 0.2)
                        placed, _ = top.place(rng, cpu, xr=xr, yaw=rng.normal(0, 0.1))
                    if placed is None:
                        if end != info["pedestal"] and rng.random() < 0.4:
                            x = end * (W / 2 - info["leg_in"] - cw - rng.uniform(0.02, 0.15))
                            y = D / 2 - 0.25 - rng.uniform(0.02, 0.15)
                        else:
                            x = end * (W / 2 + cw + rng.uniform(0.03, 0.15))
                            y = rng.uniform(-D / 2 + 0.2, D / 2 - 0.25)
                        placed = _moved(cpu, rng.normal(0, 0.1), (x, y, 0.0))
                    group += placed
            if want_printer and rng.random() < 0.35:
                placed, _ = top.place(rng, _printer(rng), yaw=rng.normal(0, 0.1))
                if placed is not None:
                    group += placed
                    want_printer = False
                    if rng.random() < 0.4:
                        group += _paper_on(rng, placed)
                    _scatter(rng, top, ["paper"] * int(rng.integers(1, 3)), group)
            if n_chairs == 0:
                group += _chair_facing(rng, "office", info, rng.uniform(-W / 4, W / 4))
            if rng.random() < 0.3:
                group += _chairs_around(rng, "office", info, ["front"])
            _scatter(rng, top, ["book"] * int(rng.integers(0, 3)) + ["paper"] * int(rng.integers(0, 3)), group)
            room.place(rng, group, against_wall=rng.random() < 0.85)
        else:
            sides = list(rng.permutation(["front", "back", "left", "right", "front", "back"]))
            n = int(rng.integers(1, 3)) if small else int(rng.integers(2, 5))
            group += _chairs_around(rng, "office", info, sides[:n])
            if not small and rng.random() < 0.2:
                placed, _ = top.place(rng, _monitor(rng))
                group += placed or []
            k = 3 if small else 4
            _scatter(rng, top, ["book"] * int(rng.integers(0, k)) + ["paper"] * int(rng.integers(0, k)), group)
            room.place(rng, group, against_wall=small and rng.random() < 0.5)
    if want_printer:
        # a printer on a cabinet, a side table or the floor by a wall, with paper on or next to it
        where = rng.choice(["cabinet", "table", "floor"], p=[0.35, 0.35, 0.3])
        if where == "cabinet":
            W, D, H = rng.uniform(0.45, 0.8), rng.uniform(0.4, 0.6), rng.uniform(0.45, 0.75)
            group = _drawer_unit(rng, W, D, H)
        elif where == "table":
            W, D, H = rng.uniform(0.5, 0.8), rng.uniform(0.45, 0.7), rng.uniform(0.5, 0.78)
            group, _ = _table(rng, W, D, H, rng.choice(["none", "apron"]))
        else:
            W, D, H, group = 0.6, 0.6, 0.0, []
        top = _Surface(W, D, H)
        placed, _ = top.place(rng, _printer(rng), yaw=rng.normal(0, 0.08), tries=60)
        if placed is not None:
            group += placed
            if where == "floor" or rng.random() < 0.5:
                group += _paper_on(rng, placed)
            if where != "floor" and rng.random() < 0.7:
                _scatter(rng, top, ["paper"], group)
            room.place(rng, group, against_wall=True)


def _home(rng, room):
    has_bed = rng.random() < 0.55
    has_sofa = rng.random() < 0.6
    if has_bed:
        boxes, extras = _bed(rng)
        for unit, (x, y), nw, nd, nh in extras:
            top = _Surface(nw, nd, nh)
            if rng.random() < 0.4:
                _scatter(rng, top, ["book"], unit)
            boxes += _moved(unit, 0.0, (x, y, 0.0))
        room.place(rng, boxes, against_wall=True)
    if has_sofa:
        boxes = _sofa(rng)
        if rng.random() < 0.6:
            # coffee table in front: a low tableTop at chair-seat height
            W, D, H = rng.uniform(0.6, 1.2), rng.uniform(0.4, 0.7), rng.uniform(0.35, 0.5)
            table, _ = _table(rng, W, D, H, rng.choice(["none", "apron"]))
            top = _Surface(W, D, H)
            if rng.random() < 0.35:
                placed, _ = top.place(rng, _laptop(rng), yaw=np.pi + rng.normal(0, 0.3))
                table += placed or []
            _scatter(rng, top, ["book"] * int(rng.integers(0, 3)), table)
            sofa_front = _extent(boxes)[2]
            boxes += _moved(table, 0.0, (rng.normal(0, 0.1), sofa_front - D / 2 - rng.uniform(0.3, 0.5), 0.0))
        room.place(rng, boxes, against_wall=True)
    n_tables = int(rng.integers(1, 3)) if (rng.random() < 0.7 or not (has_bed or has_sofa)) else 0
    for _ in range(n_tables):
        if rng.random() < 0.7:
            W, D, H = rng.uniform(0.8, 1.6), rng.uniform(0.6, 1.0), rng.uniform(0.68, 0.78)
        else:
            W, D, H = rng.uniform(0.45, 0.7), rng.uniform(0.45, 0.7), rng.uniform(0.45, 0.7)
        group, info = _table(rng, W, D, H, rng.choice(["none", "apron", "pedestal"], p=[0.5, 0.3, 0.2]))
        top = _Surface(W, D, H)
        if rng.random() < 0.5:
            placed, _ = top.place(rng, _laptop(rng), yaw=rng.normal(0, 0.3))
            group += placed or []
        _scatter(rng, top, ["book"] * int(rng.integers(0, 4)), group)
        wall = rng.random() < 0.4
        sides = ["front"] if W < 0.8 else (["front", "left", "right", "front"] if wall else
                                          list(rng.permutation(["front", "back", "left", "right"])))
        n = int(rng.integers(1, min(4, len(sides)) + 1))
        group += _chairs_around(rng, "home", info, sides[:n])
        room.place(rng, group, against_wall=wall)
    if rng.random() < 0.6:
        shelf = _shelf(rng)
        W, D, H = (lambda e: (e[1] - e[0], e[3] - e[2], e[4]))(_extent(shelf))
        top = _Surface(W - 0.04, D, H)
        _scatter(rng, top, ["book"] * int(rng.integers(0, 3)), shelf)
        room.place(rng, shelf, against_wall=True)


# -- capture ---------------------------------------------------------------------------
def _triangles(boxes):
    verts, tris, face = _box_template()
    centers = np.array([b.center for b in boxes])
    sizes = np.array([b.size for b in boxes])
    rots = np.array([b.rot for b in boxes])
    V = centers[:, None, :] + np.einsum("bij,bkj->bki", rots, verts[None] * sizes[:, None, :])
    T = (tris[None] + 8 * np.arange(len(boxes))[:, None, None]).reshape(-1, 3)
    box_of = np.repeat(np.arange(len(boxes)), len(tris))
    face_of = np.tile(face, len(boxes))
    return V.reshape(-1, 3), T, box_of, face_of


def _intrinsics(width, height):
    sx, sy = width / _KINECT_SIZE[0], height / _KINECT_SIZE[1]
    # scale pixel edges, not centres: c' = (c + 0.5) * s - 0.5
    return np.array([[_KINECT_F * sx, 0.0, (_KINECT_C[0] + 0.5) * sx - 0.5],
                     [0.0, _KINECT_F * sy, (_KINECT_C[1] + 0.5) * sy - 0.5],
                     [0.0, 0.0, 1.0]])


def _cameras(rng, room, n_views):
    """Camera-to-world poses around the room at Kinect-on-a-person height, looking in and down."""
    lo = np.array([b.corners().min(0) for b in room.boxes]).reshape(-1, 3) - 0.25
    hi = np.array([b.corners().max(0) for b in room.boxes]).reshape(-1, 3) + 0.25
    centre = np.array([room.Lx / 2, room.Ly / 2])
    phase = rng.uniform(0, 2 * np.pi)
    poses = np.zeros((n_views, 4, 4))
    for k in range(n_views):
        for _ in range(30):
            a = phase + 2 * np.pi * k / n_views + rng.normal(0, 0.2)
            eye = np.array([*(centre + rng.uniform(0.25, 0.42, 2) * (room.Lx, room.Ly) * (np.cos(a), np.sin(a))),
                            rng.uniform(1.0, 1.6)])
            if not np.any(np.all((eye > lo) & (eye < hi), axis=1)):
                break
        # like the paper's captures, most views are aimed at some furniture
        # group in front of the camera, the others at the room's middle
        groups = np.array([((q[0] + q[1]) / 2, (q[2] + q[3]) / 2) for q in room.occupied]).reshape(-1, 2)
        dist = np.linalg.norm(groups - eye[:2], axis=1)
        ok = np.flatnonzero((dist > 1.0) & ((groups - eye[:2]) @ (centre - eye[:2]) > 0))
        if len(ok) and rng.random() < 0.75:
            target = groups[rng.choice(ok)] + rng.normal(0, 0.2, 2)
        else:
            target = centre + rng.uniform(-0.2, 0.2, 2) * (room.Lx, room.Ly)
        yaw = np.arctan2(*(target - eye[:2])[::-1])
        reach = max(np.linalg.norm(target - eye[:2]), 0.5)
        pitch = np.clip(np.arctan2(eye[2] - 0.6, reach) + rng.normal(0, 0.08),
                        np.radians(10), np.radians(40))
        fwd = np.array([np.cos(yaw) * np.cos(pitch), np.sin(yaw) * np.cos(pitch), -np.sin(pitch)])
        right = np.cross(fwd, (0.0, 0.0, 1.0))
        right /= np.linalg.norm(right)
        down = np.cross(fwd, right)
        poses[k, :3, :3] = np.column_stack([right, down, fwd])
        poses[k, :3, 3] = eye
        poses[k, 3, 3] = 1.0
    return poses


def _texture(rng, nb):
    """Per-box procedural texture: two plane waves in world coordinates."""
    k1 = rng.normal(0, 1, (nb, 3)) * rng.uniform(3, 40, (nb, 1))
    k2 = rng.normal(0, 1, (nb, 3)) * rng.uniform(3, 40, (nb, 1))
    ph = rng.uniform(0, 2 * np.pi, (nb, 2))
    amp = rng.uniform(0.0, 0.08, (nb, 2))
    return k1, k2, ph, amp


def _lit(rng, room, texture, b, p, n):
    """Texture x (ambient + diffuse from a ceiling light) at points ``p`` of boxes ``b``."""
    k1, k2, ph, amp = texture
    tex = (1 + amp[b, 0] * np.sin(np.einsum("ij,ij->i", p, k1[b]) + ph[b, 0])
           + amp[b, 1] * np.sin(np.einsum("ij,ij->i", p, k2[b]) + ph[b, 1]))
    light = np.array([room.Lx / 2, room.Ly / 2, room.Hz - 0.05]) + rng.normal(0, 0.3, 3) * (1, 1, 0)
    to_l = light - p
    dist = np.linalg.norm(to_l, axis=1)
    lam = np.abs(np.einsum("ij,ij->i", n, to_l)) / np.maximum(dist, 1e-6)
    amb = rng.uniform(0.35, 0.55)
    return tex * (amb + (1 - amb) * lam / (1 + 0.05 * dist ** 2))


def _inside_other_box(points, own_box, boxes, margin=1e-4):
    """Points strictly inside a box other than their own (hidden contact faces)."""
    hidden = np.zeros(len(points), bool)
    for k, b in enumerate(boxes):
        local = np.abs((points - b.center) @ b.rot)  # rot's columns are the box axes
        inside = np.all(local < b.size / 2 - margin, axis=1) & (own_box != k)
        hidden |= inside
    return hidden


def _sample_surfaces(rng, room, boxes, classes, n_points, density):
    """Points drawn uniformly over the room's inner surfaces (no sensor, no occlusion).

    Triangles are picked in proportion to their area and points placed
    uniformly inside them; samples outside the room (the walls' and floor's
    outer faces) or inside another box (faces resting on or against
    something) are dropped, so every point lies on a surface one could touch.
    """
    V, T, box_of, face_of = _triangles(boxes)
    cls_index = {c: i for i, c in enumerate(classes)}
    tri_label = np.array([[cls_index[lab] for lab in b.labels] for b in boxes])[box_of, face_of]
    tri_color = np.array([b.colors for b in boxes])[box_of, face_of]
    A, B, C = V[T[:, 0]], V[T[:, 1]], V[T[:, 2]]
    cross = np.cross(B - A, C - A)
    area = 0.5 * np.linalg.norm(cross, axis=1)
    normal = cross / np.maximum(2 * area, 1e-12)[:, None]
    texture = _texture(rng, len(boxes))
    lo, hi = np.array([0.0, 0.0, 0.0]) - 1e-6, np.array([room.Lx, room.Ly, room.Hz]) + 1e-6

    def draw(m):
        tri = rng.choice(len(T), m, p=area / area.sum())
        r1, r2 = np.sqrt(rng.random(m)), rng.random(m)
        p = ((1 - r1)[:, None] * A[tri] + (r1 * (1 - r2))[:, None] * B[tri]
             + (r1 * r2)[:, None] * C[tri])
        keep = np.all((p >= lo) & (p <= hi), axis=1)
        keep[keep] &= ~_inside_other_box(p[keep], box_of[tri[keep]], boxes)
        return p[keep], tri[keep]

    # the share of the mesh's area that is inside the room, measured on a first draw
    probe = 20_000
    p, tri = draw(probe)
    share = max(len(p) / probe, 1e-3)
    inner_area = share * area.sum()
    target = n_points if n_points is not None else max(int(round(density * inner_area)), 1)
    while len(p) < target:
        q, t = draw(int((target - len(p)) / share * 1.1) + 16)
        p, tri = np.concatenate([p, q]), np.concatenate([tri, t])
    sel = np.sort(rng.choice(len(p), target, replace=False))
    p, tri = p[sel], tri[sel]
    col = tri_color[tri] * _lit(rng, room, texture, box_of[tri], p, normal[tri])[:, None] * 1.15
    col = np.clip(col + rng.normal(0, 0.02, col.shape), 0.0, 1.0)
    return p, col, tri_label[tri], box_of[tri]


def _capture(rng, room, boxes, poses, K, width, height, classes):
    import open3d as o3d

    V, T, box_of, face_of = _triangles(boxes)
    cls_index = {c: i for i, c in enumerate(classes)}
    tri_label = np.array([[cls_index[l] for l in b.labels] for b in boxes])[box_of, face_of]
    tri_color = np.array([b.colors for b in boxes])[box_of, face_of]
    texture = _texture(rng, len(boxes))

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(V.astype(np.float32)), o3d.core.Tensor(T.astype(np.uint32)))

    n_views = len(poses)
    u, v = np.meshgrid(np.arange(width), np.arange(height))
    u, v = u.ravel(), v.ravel()
    d_cam = np.column_stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones(len(u))])
    # z-component 1 in the camera frame, so t_hit is the Kinect's depth z
    d = np.einsum("vij,nj->vni", poses[:, :3, :3], d_cam).reshape(-1, 3)
    o = np.repeat(poses[:, :3, 3], len(u), axis=0)
    ans = scene.cast_rays(o3d.core.Tensor(np.hstack([o, d]).astype(np.float32)))
    t = ans["t_hit"].numpy().astype(float)
    hit = np.flatnonzero(np.isfinite(t))
    tri = ans["primitive_ids"].numpy()[hit].astype(np.int64)
    n = ans["primitive_normals"].numpy()[hit].astype(float)
    p = o[hit] + t[hit, None] * d[hit]
    view = hit // len(u)

    # colour: albedo x texture x (ambient + diffuse from a ceiling light), then
    # per-view exposure / white balance and sensor noise
    lit = _lit(rng, room, texture, box_of[tri], p, n)
    gain = rng.uniform(0.88, 1.12, (n_views, 1)) * (1 + rng.normal(0, 0.03, (n_views, 3)))
    col = tri_color[tri] * lit[:, None] * gain[view] * 1.15
    col = np.clip(col + rng.normal(0, 0.02, col.shape), 0.0, 1.0)
    images = np.zeros((n_views * len(u), 3), np.float32)
    images[hit] = col
    images = images.reshape(n_views, height, width, 3)

    # Kinect depth: range limits, no return at grazing incidence, noise growing with z^2
    z = t[hit]
    cos_inc = np.abs(np.einsum("ij,ij->i", n, d[hit])) / np.linalg.norm(d[hit], axis=1)
    keep = (z >= _MIN_DEPTH) & (z <= _MAX_DEPTH) & (cos_inc > 0.1)
    z = z[keep]
    z_noisy = z + (0.0012 + 0.0019 * (z - 0.4) ** 2) * rng.standard_normal(len(z))
    rays = hit[keep]
    points = o[rays] + z_noisy[:, None] * d[rays]
    pix = rays % len(u)
    return (points, col[keep], view[keep], np.column_stack([u[pix], v[pix]]),
            tri_label[tri[keep]], images, box_of[tri[keep]])


def _voxel_thin(rng, points, n):
    """Indices of about ``n`` points, one per voxel, the surplus dropped at random."""
    N = len(points)
    if n >= N:
        return np.arange(N)
    order = rng.permutation(N)
    p = points[order] - points.min(0)

    def keep(size):
        return np.unique(voxel_keys(p, size), return_index=True)[1]

    # a scan is a surface: the voxel count goes as 1/size^2
    size = np.sqrt(N / n) * 0.01
    best = None
    for _ in range(12):
        idx = keep(size)
        if len(idx) >= n:
            best = idx
            if len(idx) <= 1.05 * n:
                break
        size *= np.clip(np.sqrt(len(idx) / n), 0.8, 1.5) * (0.99 if len(idx) < n else 1.0)
    if best is None:
        best = np.arange(N)
    if len(best) > n:
        best = rng.choice(best, n, replace=False)
    return np.sort(order[best])


def _simulate(rng, kind, index, n_views, width, height, n_points, capture="kinect",
              density=None):
    classes = _CLASSES[kind]
    room = _Room(rng)
    (_office if kind == "office" else _home)(rng, room)
    metadata = {"kind": kind, "room_size": (room.Lx, room.Ly, room.Hz), "classes": classes}
    if capture == "surface":
        boxes = room.shell(rng) + room.boxes
        pts, col, lab, box = _sample_surfaces(rng, room, boxes, classes, n_points, density)
        scene = Scene(points=pts, colors=col, labels=np.asarray(classes)[lab],
                      name=f"{kind}_{index:03d}", metadata={**metadata, "capture": "surface"})
        return scene, box
    poses = _cameras(rng, room, n_views)
    boxes = room.shell(rng) + room.boxes
    K = _intrinsics(width, height)
    pts, col, view, pix, lab, images, box = _capture(rng, room, boxes, poses, K, width, height, classes)
    if n_points is not None:
        sel = _voxel_thin(rng, pts, n_points)
        pts, col, view, pix, lab, box = pts[sel], col[sel], view[sel], pix[sel], lab[sel], box[sel]
    scene = Scene(points=pts, colors=col, camera_index=view, cameras=poses, intrinsics=K, pixels=pix,
                  images=images, labels=np.asarray(classes)[lab], name=f"{kind}_{index:03d}",
                  metadata=metadata)
    return scene, box


def make_indoor_scenes(n_scenes=4, *, kind="office", n_views=8, image_size=(160, 120),
                       n_points=None, capture="kinect", point_density=3000.0,
                       random_state=None):
    """Simulated Kinect scans of randomly furnished offices or homes, labelled per point.

    Each scene is a room of random size (3-6 m a side, 2.5-3 m high) with
    furniture built from boxes and placed with the contextual regularities
    of Koppula et al. (2011): monitors on tables with the keyboard in front
    and a chair facing them, CPUs on the floor beside or under the desk,
    printers on a table or cabinet with paper on or next to them; in homes
    beds with pillows at the head and the quilt on top, sofas (arms, base,
    back rest) with a coffee table, dining tables with chairs and laptops,
    shelves with books.  Locally alike classes (table tops, chair seats and
    CPU tops; printer and CPU sides; keyboards, books and paper; pillows and
    quilts; table legs and chair back bars) share size, height and colour
    ranges so that only context separates them.

    The room is captured by ``n_views`` Kinect-like cameras (intrinsics of
    the 640x480 Kinect scaled to ``image_size``) 1.0-1.6 m high around the
    room, looking inwards and 10-35 degrees down.  Depth has the Kinect's
    noise, standard deviation ``0.0012 + 0.0019 * (z - 0.4)**2`` m at depth
    ``z``; rays with no hit, a depth outside 0.4-6 m or grazing incidence
    give no point.  The views are merged into one cloud.

    With ``capture="surface"`` there is no sensor: points are drawn
    uniformly over every surface inside the room, occluded or not (as data
    sets sampled from meshes are), without depth noise, and the scene has
    no cameras, images or pixels.  Faces resting on or against another box
    (a monitor's bottom on the table, the floor under a cabinet) give no
    points.

    Parameters
    ----------
    n_scenes : int, default=4
        Number of scenes, >= 1.
    kind : {"office", "home"}, default="office"
        Room type; the classes are :data:`OFFICE_CLASSES` or
        :data:`HOME_CLASSES`.
    n_views : int, default=8
        Camera views per scene, >= 1.
    image_size : (int, int), default=(160, 120)
        ``(width, height)`` of every view in pixels.  Each view gives at
        most ``width * height`` points; about 1M points need e.g.
        ``image_size=(640, 480), n_views=4``.
    n_points : int, default=None
        Thin the merged cloud on a voxel grid (one random point per voxel,
        the voxel size searched to keep slightly more than ``n_points``,
        the surplus dropped at random) to exactly ``n_points``.  A scene
        that captured fewer points keeps them all.  ``None`` keeps every
        captured point (about 100k at the default size).  With
        ``capture="surface"``, exactly ``n_points`` samples.
    capture : {"kinect", "surface"}, default="kinect"
        Kinect-like views merged into one cloud, or uniform samples of the
        room's surfaces with no sensor model.
    point_density : float, default=3000.0
        Samples per square metre of surface with ``capture="surface"`` and
        ``n_points=None`` (about 200k points for a 5 x 4 m room, near the
        density of a merged Kinect scan thinned to 1.5 cm voxels).
    random_state : int, numpy.random.Generator or None, default=None
        Seed of ``numpy.random.default_rng``; the same seed gives identical
        scenes.

    Returns
    -------
    scenes : list of Scene
        Scenes named ``"<kind>_000"``, ``"<kind>_001"``, ... with
        ``points`` (z up, metres, room corner at the origin), ``colors`` in
        [0, 1], string ``labels``, ``camera_index``, ``pixels`` (u, v),
        ``cameras`` (camera-to-world poses, x right, y down, z forward),
        ``intrinsics`` and float32 ``images`` (black where a ray hit
        nothing).  ``metadata`` holds ``kind``, ``room_size`` and
        ``classes``.

    Examples
    --------
    >>> from sklearn_scenecrf.pointcloud import make_indoor_scenes, OFFICE_CLASSES
    >>> scene = make_indoor_scenes(1, n_views=2, image_size=(80, 60), random_state=0)[0]
    >>> scene.name, scene.images.shape
    ('office_000', (2, 60, 80, 3))
    >>> set(scene.labels) <= set(OFFICE_CLASSES)
    True
    """
    n_scenes = check_int("n_scenes", n_scenes, 1)
    if kind not in _CLASSES:
        raise ValueError(f"kind must be 'office' or 'home', got {kind!r}")
    n_views = check_int("n_views", n_views, 1)
    try:
        width, height = image_size
    except (TypeError, ValueError):
        raise ValueError(f"image_size must be (width, height), got {image_size!r}") from None
    width = check_int("image_size width", width, 2)
    height = check_int("image_size height", height, 2)
    if n_points is not None:
        n_points = check_int("n_points", n_points, 1)
    if capture not in ("kinect", "surface"):
        raise ValueError(f"capture must be 'kinect' or 'surface', got {capture!r}")
    if (isinstance(point_density, bool) or not isinstance(point_density, (int, float, np.number))
            or not np.isfinite(point_density) or point_density <= 0):
        raise ValueError(f"point_density must be a positive number, got {point_density!r}")
    rng = np.random.default_rng(random_state)
    return [_simulate(rng, kind, i, n_views, width, height, n_points, capture,
                      float(point_density))[0] for i in range(n_scenes)]
