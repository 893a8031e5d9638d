"""The silhouettes' own warnings: is a photographed drape test's outline what it seems?

`fitkoch._fit.image.fit_image` and the command line add them to a fit's
(`fitkoch._diagnose`), each `"code: sentence with the numbers"`; numpy only. The codes
and their thresholds (module constants, never reassigned):

- `blur` (silhouettes; `blur_warnings`): the edge is soft, its grey rising over more than
  `SHARP_EDGE` = 2 px (every real drape test: 1.75-2) by `BLUR_SHARE` = 10 % of a fold's
  width: a real drape test blurred (Gaussian, sigma 2 px) kept its fold count and drape
  coefficient, but its `second_level` fell from 0.57 to 0.41 and its turns from 1.16 to
  1.02 rad, with no other warning.
- `shadow` (silhouettes; `shadow_warnings`): more than `SHADOW_SHARE` = 2 % of the
  silhouette's inside is of a second, lighter tone, below the threshold but nearer it than
  the object's own level: a shadow beside a real drape test (grey 0.43, 10 px wide) was
  taken into the outline, 6 nodes for 7 and a drape coefficient of 0.861 for 0.744, warned
  only `latents_at_cap` and `large_turns`; the threshold it suggests gives 7 and 0.731.
  Every real drape test's silhouette is of one tone (a share of 0).
- `drape_scale` (silhouettes with a scale; `drape_warnings`): the drape coefficient lies
  outside [0, 1], the outline's area below the support disc's or above the flat
  specimen's, which no drape test gives: the scale (cm per pixel) or the diameters are
  wrong (a scale ten times too large gave a coefficient of 97, ten times too small -0.55).
  Or the outline's length lies outside `HEM_LENGTH` of the specimen's circumference `π·D`:
  the hem seen from above is shorter than it is (its folds rise and fall), never longer,
  and the real drape tests of `../shared/drape_real` measure 0.917-0.966 of it (samples
  1-9, on which the range was chosen; 0.903-0.959 on the hold-out samples 10-12), from a
  fabric of drape coefficient 0.12 to one of 0.76. A scale 10 % off had moved a drape
  test's coefficient from 0.46 to 0.26 or 0.68, a 36 cm specimen given for 30 to 0.27,
  and a camera tilted to foreshorten the drape by 10 % to 0.36, each without a warning;
  the length (0.847, 1.040, 0.786 and 0.90 of `π·D`) warns the first three. (A scale 10 %
  too large is caught on drapes of a ratio over 0.93, most of those measured; 10 % too
  small below 0.94, about half; a tilt under some 15 % is not.) A point file's
  outline is checked where it is dense enough to measure its length (`LENGTH_POINTS` a
  node).
"""

from __future__ import annotations

import math

import numpy as np

SHARP_EDGE = 2.0          # blur: a sharp photo's edge width (px; real drape tests: 1.75-2) ...
BLUR_SHARE = 0.1          # ... and the share of a fold's width that the blur beyond it may take
SHADOW_SHARE = 0.02       # shadow: a silhouette's second tone over this share of its inside
HEM_LENGTH = (0.85, 1.02)  # drape_scale: an outline's length over the specimen's circumference
LENGTH_POINTS = 30        # ... measured on outlines of this many points a node or more

__all__ = ["drape_warnings", "blur_warnings", "shadow_warnings"]


def drape_warnings(metrics, *, specimen_diameter: float = 30.0,
                   disc_diameter: float = 18.0, points: int | None = None) -> tuple[str, ...]:
    """A silhouette's `drape_scale` warning (see the module's documentation): its drape
    coefficient (`metrics`, a `DrapeMetrics`) outside [0, 1], or its outline's length
    outside `HEM_LENGTH` of the specimen's circumference. `()` without a scale (no
    coefficient) or where both lie inside. `points`: the outline's number of points,
    where it may be too sparse to measure its length (a point file's; `None`: a traced
    outline, dense)."""
    dc = metrics.drape_coefficient
    if dc is None:
        return ()
    if not 0 <= dc <= 1:
        which, d = ("disc", disc_diameter) if dc < 0 else ("flat specimen", specimen_diameter)
        return (f"drape_scale: the outline's area {metrics.area:.4g} cm² is "
                f"{'below' if dc < 0 else 'above'} the {which}'s ({math.pi * d * d / 4:.4g} "
                f"cm², {d:g} cm across), so its drape coefficient {dc:.3g} lies outside "
                "[0, 1]: the scale (cm per pixel) or the diameters are wrong.",)
    circumference = math.pi * specimen_diameter
    ratio = metrics.perimeter / circumference
    dense = points is None or points >= LENGTH_POINTS * max(metrics.nodes, 1)
    if not dense or HEM_LENGTH[0] <= ratio <= HEM_LENGTH[1]:
        return ()
    why = ("longer than the hem itself, which its outline seen from above cannot be"
           if ratio > 1 else "a hem seen from above is shorter than itself, but by 3-10 % on "
           "the drape tests measured")
    return (f"drape_scale: the outline is {metrics.perimeter:.3g} cm long, {ratio:.3f} of the "
            f"specimen's circumference ({circumference:.3g} cm, {specimen_diameter:g} cm "
            f"across): {why}. The scale (cm per pixel) or the specimen's diameter is wrong, "
            "or the camera was not square above the drape (its drape coefficient "
            f"{dc:.3f} would be wrong with them).",)


def blur_warnings(edge: float, points, n: int) -> tuple[str, ...]:
    """A silhouette's `blur` warning (see the module's documentation): its edge (`edge`,
    `Outline.edge`, px) wider than a sharp photo's `SHARP_EDGE` by more than `BLUR_SHARE`
    of a fold's width (the outline's perimeter, `points` in px, over the fit's `n`)."""
    from ._spline import _seg_lengths

    fold = float(_seg_lengths(np.asarray(points, float), True, np).sum()) / n
    if not np.isfinite(edge) or (edge - SHARP_EDGE) <= BLUR_SHARE * fold:
        return ()
    return (f"blur: the silhouette's edge is soft (its grey rises over {edge:.1f} px, a sharp "
            f"photo's over about {SHARP_EDGE:g}; the blur takes "
            f"{(edge - SHARP_EDGE) / fold:.0%} of a fold's width): the outline is traced "
            "through it, which rounds the folds off, so the fold shapes (second_level, the "
            "fold height, the turns) come out below the cloth's; photograph it in focus.",)


def shadow_warnings(tone) -> tuple[str, ...]:
    """A silhouette's `shadow` warning (see the module's documentation): a second, lighter
    tone (`tone`: `Outline.tone`, its share of the inside and a threshold that leaves it
    out) over `SHADOW_SHARE` of the silhouette."""
    share, cut = tone
    if not share > SHADOW_SHARE:
        return ()
    return (f"shadow: {share:.0%} of the silhouette is of a lighter grey than the rest, "
            "between its level and the threshold: a shadow or a translucent rim taken into "
            f"the outline (or a patterned cloth); if so, --threshold {cut:.2f} "
            f"(threshold={cut:.2f}) leaves it out.",)
