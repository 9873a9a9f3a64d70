"""An RGB picture of the scene: slots as rings, vehicles as discs, north up
and east to the right (x north, y east, as MAVLink's local frame)."""

import numpy as np

SIZE = 400
MARGIN = 30
PALETTE = np.array([[31, 119, 180], [255, 127, 14], [44, 160, 44], [214, 39, 40], [148, 103, 189],
                    [140, 86, 75], [227, 119, 194], [127, 127, 127], [188, 189, 34], [23, 190, 207]],
                   dtype=np.uint8)


def _disc(img, r, c, radius, colour, ring=False):
    h, w, _ = img.shape
    rr, cc = np.ogrid[:h, :w]
    d2 = (rr - r) ** 2 + (cc - c) ** 2
    mask = d2 <= radius ** 2
    if ring:
        mask &= d2 >= (radius - 2) ** 2
    img[mask] = colour


def draw(vehicles, slots, highlight=None, size=SIZE):
    """vehicles (m, 2) and slots (n, 2) in metres; ``highlight`` marks the
    slot of a single-vehicle view. Returns a (size, size, 3) uint8 array."""
    vehicles = np.asarray(vehicles, dtype=float).reshape(-1, 2)
    slots = np.asarray(slots, dtype=float).reshape(-1, 2)
    pts = np.concatenate([vehicles, slots])
    centre = (pts.max(0) + pts.min(0)) / 2
    half = max(float(np.abs(pts - centre).max()), 5.0)
    scale = (size / 2 - MARGIN) / half
    img = np.full((size, size, 3), 255, dtype=np.uint8)

    def pixel(p):
        return size / 2 - (p[0] - centre[0]) * scale, size / 2 + (p[1] - centre[1]) * scale

    for i, s in enumerate(slots):
        colour = PALETTE[i % len(PALETTE)] if highlight is None or i == highlight else np.array([170] * 3, np.uint8)
        _disc(img, *pixel(s), 9, colour, ring=True)
    for i, v in enumerate(vehicles):
        colour = PALETTE[(highlight if highlight is not None else i) % len(PALETTE)]
        _disc(img, *pixel(v), 5, colour)
    return img
