"""Strokes joined: the order and directions of pieces of one line (strokes of a tracing,
pieces of a hem line broken in an image) that join them with the shortest jumps.
"""

from __future__ import annotations

import numpy as np

__all__ = ["shortest_joining", "join_strokes", "MAX_STROKES"]


def shortest_joining(k: int, gap, closed: bool):
    """The order and directions of `k` strokes whose joins `gap((i, oi), (j, oj))` sum
    least (an open chain, or a loop back to stroke 0 forwards), over every order (the
    subsets' dynamic programme): `(cost, [(stroke, reversed), ...])`."""
    full = (1 << k) - 1
    starts = [(0, 0)] if closed else [(i, o) for i in range(k) for o in (0, 1)]
    table = {(1 << i, i, o): (0.0, None) for i, o in starts}
    for mask in range(1, full + 1):
        for i in range(k):
            for o in (0, 1):
                here = table.get((mask, i, o))
                if here is None:
                    continue
                for j in range(k):
                    if mask >> j & 1:
                        continue
                    for oj in (0, 1):
                        key, cost = (mask | 1 << j, j, oj), here[0] + gap((i, o), (j, oj))
                        if key not in table or cost < table[key][0]:
                            table[key] = (cost, (mask, i, o))
    finals = [(c + (gap((i, o), (0, 0)) if closed else 0.0), (full, i, o))
              for (m, i, o), (c, _) in table.items() if m == full]
    if not finals:
        return None
    cost, key = min(finals)
    path = []
    while key is not None:
        path.append(key[1:])
        key = table[key][1]
    return cost, path[::-1]


OVERLAP = 0.2     # pieces of one line overlap along it by at most this share of the shorter
MAX_STROKES = 8   # the most strokes joined (`shortest_joining` tries every order: 2^k·k²)


def join_strokes(strokes):
    """Ordered polylines `strokes` (each `(m, 2)`, two or more) joined into one: in the order
    and directions of `shortest_joining` (an open line). **Returns:** the joined points, or
    `None` where two strokes lie side by side rather than one after the other, as two hems
    do: their extents along the joined line's main axis overlap by more than `OVERLAP` of
    the shorter one's; or where there are more than `MAX_STROKES` of them."""
    if len(strokes) > MAX_STROKES:
        return None
    ends = np.array([[s[0], s[-1]] for s in strokes], float)

    def gap(a, b):
        (i, oa), (j, ob) = a, b
        return float(np.linalg.norm(ends[i, 1 - oa] - ends[j, ob]))

    _, path = shortest_joining(len(strokes), gap, closed=False)
    parts = [np.asarray(strokes[i], float)[::-1] if o else np.asarray(strokes[i], float)
             for i, o in path]
    line = np.concatenate(parts)
    axis = np.linalg.svd(line - line.mean(0), full_matrices=False)[2][0]
    spans = sorted((float(np.min(q @ axis)), float(np.max(q @ axis))) for q in parts)
    for (lo1, hi1), (lo2, hi2) in zip(spans[:-1], spans[1:]):
        shorter = min(hi1 - lo1, hi2 - lo2)
        if min(hi1, hi2) - lo2 > OVERLAP * max(shorter, 1e-12):
            return None
    return line
