"""A hem line in an image traced: its skeleton as one ordered path (`trace_line`), and a
line broken into pieces (a gap, a pin across it) traced piece by piece and joined
(`line_pieces`).
"""

from __future__ import annotations

import math

import numpy as np

from ._strokes import MAX_STROKES, join_strokes

__all__ = ["trace_line", "line_pieces"]

SPUR_WIDTHS = 3.0      # side branches of a line's skeleton up to this many widths are spurs
THIN = 0.2             # a piece of a line: at most this wide for its skeleton's length


def trace_line(mask, name: str) -> np.ndarray:
    """A line's skeleton as one ordered path: the longest geodesic between two of its
    pixels (two Dijkstra sweeps over the skeleton's pixel graph). Side branches longer than
    `SPUR_WIDTHS` line widths mean the line branches: an error."""
    import scipy.sparse.csgraph as csgraph
    import skimage.graph
    import skimage.morphology

    from ._greys import ImageError

    skel = skimage.morphology.skeletonize(mask)
    graph, nodes = skimage.graph.pixel_graph(skel, connectivity=2)
    if nodes.size < 4:
        raise ImageError(f"{name}: the line is too short to trace ({nodes.size} pixels)")
    n_comp, comp = csgraph.connected_components(graph, directed=False)
    if n_comp > 1:  # the mask is one component; its skeleton can shed specks
        big = np.argmax(np.bincount(comp))
        keep = np.flatnonzero(comp == big)
        graph, nodes = graph[keep][:, keep], nodes[keep]
    dist = csgraph.dijkstra(graph, directed=False, indices=0)
    a = int(np.argmax(np.where(np.isfinite(dist), dist, -1)))
    dist, pred = csgraph.dijkstra(graph, directed=False, indices=a, return_predecessors=True)
    b = int(np.argmax(np.where(np.isfinite(dist), dist, -1)))
    path = [b]
    while path[-1] != a:
        path.append(int(pred[path[-1]]))
    on_path = np.zeros(nodes.size, bool)
    on_path[path] = True
    width = mask.sum() / max(dist[b], 1.0)
    spur = max(4.0, SPUR_WIDTHS * width)
    # Side branches: what is left of the skeleton off the path (and off its neighbours).
    near_path = on_path | (graph[on_path].sum(axis=0).A1 > 0)
    off = np.flatnonzero(~near_path)
    if off.size:
        _, lab = csgraph.connected_components(graph[off][:, off], directed=False)
        sizes = np.bincount(lab)
        longest = sizes.max()
        if longest > spur:
            # The longest "branch" of a loop is its other half, from one end of the path
            # to the other: a closed line, said so (it had been called a branching one).
            branch = np.stack(np.unravel_index(nodes[off[lab == np.argmax(sizes)]],
                                               mask.shape), axis=1)
            ends = np.stack(np.unravel_index(nodes[[a, b]], mask.shape), axis=1)
            reach = np.abs(branch[:, None, :] - ends[None]).max(axis=2).min(axis=0)
            if np.all(reach <= max(3.0, 2 * width)):
                raise ImageError(f"{name}: the line closes on itself: give a closed hem as a "
                                 "silhouette (--silhouette) or an open line")
            raise ImageError(f"{name}: the line branches (a side branch of {longest} pixels): "
                             "trace one hem line without crossings")
    if dist[b] < 4:
        raise ImageError(f"{name}: the line is too short to trace")
    rows, cols = np.unravel_index(nodes[path[::-1]], mask.shape)
    if _closes(rows, cols, width):
        raise ImageError(f"{name}: the line closes on itself: give a closed hem as a "
                         "silhouette (--silhouette) or an open line")
    return np.stack([cols, rows], axis=1).astype(float)


def _closes(rows, cols, width: float) -> bool:
    """A traced path whose two ends are about a line width apart came from a loop."""
    gap = math.hypot(rows[0] - rows[-1], cols[0] - cols[-1])
    return gap <= max(3.0, 2 * width) and len(rows) > 20


def line_pieces(masks, name: str):
    """The pieces `masks` (boolean, one component each; two or more) of one broken hem
    line, traced (`trace_line`) and joined in order (`join_strokes`): `(points, mask)`, or
    `None` where they are not pieces of one line: a piece not thin (its width, area over
    skeleton length, above `THIN` of that length: a blob, a silhouette), pieces side by
    side (`join_strokes`), or more than `MAX_STROKES` pieces."""
    import skimage.morphology

    if len(masks) > MAX_STROKES:    # a dashed line, or many objects: not joined
        return None
    for m in masks:
        length = max(int(skimage.morphology.skeletonize(m).sum()), 1)
        if m.sum() / length > THIN * length:
            return None
    joined = join_strokes([trace_line(m, name) for m in masks])
    if joined is None:
        return None
    return joined, np.logical_or.reduce(masks)
