"""Felzenszwalb's 31-dimensional HOG cell features (the paper's N3), in numpy.

OpenCV's ``HOGDescriptor`` computes the Dalal-Triggs block descriptor, not the
per-cell 31-vector of Felzenszwalb et al. (2010) that the paper averages over
a segment's image blocks, so it is written here.
"""

import numpy as np

__all__ = ["felzenszwalb_hog", "N_HOG"]

#: Length of one cell's feature vector: 18 contrast-sensitive orientations,
#: 9 contrast-insensitive ones and 4 texture-energy (gradient energy) terms.
N_HOG = 31
_ALPHA = 0.2  # truncation of the normalised histograms
_EPS = 1e-4


def felzenszwalb_hog(image, cell_size=8):
    """31 HOG features per ``cell_size`` x ``cell_size`` cell of an RGB image.

    Per pixel the colour channel with the largest gradient gives the
    gradient; orientations are hard-binned into 18 sensitive bins, and votes
    go to the pixel's cell weighted by magnitude (no spatial interpolation).
    Each cell is normalised by the energies of the four 2x2 cell blocks that
    contain it, truncated at 0.2, and summarised as 18 + 9 orientation sums
    and 4 texture terms, as in Felzenszwalb et al., "Object detection with
    discriminatively trained part-based models" (PAMI 2010).

    Parameters
    ----------
    image : ndarray of shape (height, width, 3) or (height, width)
        Floats (any range) or uint8.
    cell_size : int, default=8

    Returns
    -------
    ndarray of shape (height // cell_size, width // cell_size, 31)

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_scenecrf.features import felzenszwalb_hog
    >>> img = np.zeros((32, 32, 3)); img[:, 16:] = 1.0  # a vertical edge
    >>> h = felzenszwalb_hog(img, cell_size=8)
    >>> h.shape
    (4, 4, 31)
    """
    img = np.asarray(image, dtype=np.float64)
    if img.ndim == 2:
        img = img[:, :, None]
    if img.ndim != 3:
        raise ValueError(f"image must be (height, width[, channels]), got shape {img.shape}")
    cell_size = int(cell_size)
    if cell_size < 2:
        raise ValueError("cell_size must be >= 2")
    H, W = img.shape[:2]
    ch, cw = H // cell_size, W // cell_size
    if ch < 1 or cw < 1:
        raise ValueError(f"image {H}x{W} is smaller than one {cell_size}-pixel cell")
    dx = np.zeros_like(img)
    dy = np.zeros_like(img)
    dx[:, 1:-1] = img[:, 2:] - img[:, :-2]
    dy[1:-1] = img[2:] - img[:-2]
    mag2 = dx ** 2 + dy ** 2
    best = np.argmax(mag2, axis=2)[..., None]
    gx = np.take_along_axis(dx, best, 2)[..., 0]
    gy = np.take_along_axis(dy, best, 2)[..., 0]
    mag = np.sqrt(np.take_along_axis(mag2, best, 2)[..., 0])
    angle = np.arctan2(gy, gx) % (2 * np.pi)
    obin = np.minimum((angle / (2 * np.pi) * 18).astype(int), 17)

    # crop to whole cells, then one bincount over (cell, orientation)
    Hc, Wc = ch * cell_size, cw * cell_size
    rows = np.arange(Hc)[:, None] // cell_size
    cols = np.arange(Wc)[None, :] // cell_size
    cell = (rows * cw + cols).ravel()
    code = cell * 18 + obin[:Hc, :Wc].ravel()
    hist = np.bincount(code, weights=mag[:Hc, :Wc].ravel(),
                       minlength=ch * cw * 18).reshape(ch, cw, 18)

    insensitive = hist[..., :9] + hist[..., 9:]
    energy = np.sum(insensitive ** 2, axis=2)
    # block energies of the 2x2 blocks around every cell corner (edge-padded)
    e = np.pad(energy, 1, mode="edge")
    block = e[:-1, :-1] + e[1:, :-1] + e[:-1, 1:] + e[1:, 1:]  # (ch+1, cw+1)
    norms = np.stack([block[:-1, :-1], block[:-1, 1:], block[1:, :-1], block[1:, 1:]],
                     axis=-1)
    inv = 1.0 / np.sqrt(norms + _EPS)  # (ch, cw, 4)
    sens_n = np.minimum(hist[..., None, :] * inv[..., :, None], _ALPHA)  # (ch, cw, 4, 18)
    ins_n = np.minimum(insensitive[..., None, :] * inv[..., :, None], _ALPHA)
    out = np.empty((ch, cw, N_HOG))
    out[..., :18] = 0.5 * sens_n.sum(axis=2)
    out[..., 18:27] = 0.5 * ins_n.sum(axis=2)
    out[..., 27:] = 0.2357 * sens_n.sum(axis=3)
    return out
