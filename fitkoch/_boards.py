"""Where the object an image's threshold found is the surface under the real one: a white
board (or a paper disc) under a drape with the dark table round it, taken for a light object
with the drape as its hole (`on_a_board`), or a sheet of paper of the object's own class
with a hem line on it (`on_a_sheet`). `fitkoch._image` reads the board again, its
surroundings at its own level, and finds the object on it."""

from __future__ import annotations

import numpy as np

from ._pixels import erode, label, otsu

BOARD_HOLE = 0.01      # a hole this large (of the object's filled area) is an object on a board ...
BOARD_SOLID = 0.2      # ... where the board covers this much of it (a hem line's ring does not)
SHEET_GAP = 0.25       # an object on a sheet of its own class: this much darker than the sheet


def on_a_board(main, filled, min_area: int) -> bool:
    """Whether the object found, `main`, is a board with the object on it: a white sheet
    or a paper disc under a drape, photographed with the dark table round it, so that the
    border is dark and the sheet was taken for a light object, its drape for a hole in it
    (a real drape test in a 25-pixel dark frame had been fitted as a 4-node square, IoU
    1.000, no warning). Asked of a light object only (`fitkoch._image`): a dark drape
    with a light hole (the disc showing through) is a drape, its hole filled; a board's outer
    shape (a disc, a sheet) is no rounder than a stiff fabric's drape, so shape cannot tell
    them apart. Its largest hole holds `BOARD_HOLE` of it or more, and it is not a thin
    ring (a closed hem line, whose inside is its hole): it covers `BOARD_SOLID` of its
    filled area. No real drape test's silhouette has a hole at all."""
    holes = filled & ~main
    if not holes.any() or main.sum() < BOARD_SOLID * filled.sum():
        return False
    areas = np.bincount(label(holes).ravel())[1:]
    return bool(areas.max() >= max(min_area, BOARD_HOLE * filled.sum()))


def on_a_sheet(grey, filled, dark: bool, min_area: int):
    """The level of a sheet that the object found (`filled`) is, where it is one: a hem
    line traced on grey paper, photographed or turned with white round the paper, so that
    the threshold fell between the paper and the white and the paper was taken for the
    object (a 4-node "silhouette" of the sheet, warned only by the misfit). Inside it, Otsu's
    threshold of its own levels parts a minority darker (for a dark object; lighter for a
    light one) by `SHEET_GAP` or more of grey, clear of its edge: the object on it. A real
    drape test's inside splits only at its anti-aliased edge (the minority touches the
    edge), a shadow taken in is the lighter part, not the darker. **Returns:** the
    sheet's grey level, or None."""
    g = np.asarray(grey, float) if dark else 1.0 - np.asarray(grey, float)
    values = g[filled]
    cut = otsu(values)
    ink = filled & (g < cut)
    if not ink.any() or ink.sum() >= 0.5 * filled.sum() or (ink & ~erode(filled, 1)).any():
        return None
    sheet = float(np.median(g[filled & (g >= cut)]))
    if sheet - float(np.mean(g[ink])) < SHEET_GAP or ink.sum() < min_area:
        return None
    return sheet if dark else 1.0 - sheet
