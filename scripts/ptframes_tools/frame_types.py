"""Frame types and per-vertex frame weights, without Blender.

A frame type is a pair of weights in [0, 1] (0 = limit surface, 1 = cage): translation t and
rotation r (DreamWorks TM 2013-001; ptframes README "The method"). This module holds the presets,
the blend a brush stroke applies, the smoothing of weights across mesh edges and the preview colours.
"""

#: The memo's frame types as (translation, rotation) weights.
FRAME_TYPES = {
    'POLY': (1.0, 1.0),
    'LIMIT': (0.0, 0.0),
    'POLY_TRANSLATION': (1.0, 0.0),
}

#: Preview colours (linear RGB) of the pure frame types; blends interpolate between them.
PREVIEW_COLORS = {
    'LIMIT': (0.10, 0.35, 1.00),
    'POLY_TRANSLATION': (0.10, 0.85, 0.25),
    'POLY': (1.00, 0.20, 0.10),
}


def weights_of(frame_type):
    """(t, r) of a frame type name; raises ValueError naming the accepted names."""
    try:
        return FRAME_TYPES[frame_type]
    except KeyError:
        raise ValueError("unknown frame type %r (expected one of %s)"
                         % (frame_type, ", ".join(sorted(FRAME_TYPES)))) from None


def blend_towards(start, target, amount):
    """start + amount * (target - start), amount in [0, 1] clamped: what a stroke of strength
    `amount` does to a weight."""
    amount = min(1.0, max(0.0, amount))
    return start + amount * (target - start)


def smooth(weights, neighbours, iterations=4, factor=0.5, movable=None):
    """Laplacian smoothing of per-vertex weights across mesh edges.

    weights     list of floats, one per vertex
    neighbours  list of lists: the vertices sharing an edge with each vertex
    iterations  smoothing passes
    factor      how far each pass moves a weight toward its neighbours' mean, in [0, 1]
    movable     optional set of vertex indices allowed to change (None: all)
    Returns a new list; weights stay in the range of the input.
    """
    w = list(weights)
    for _ in range(max(0, int(iterations))):
        nxt = list(w)
        for i, ring in enumerate(neighbours):
            if not ring or (movable is not None and i not in movable):
                continue
            mean = sum(w[j] for j in ring) / len(ring)
            nxt[i] = w[i] + factor * (mean - w[i])
        w = nxt
    return w


def preview_color(t, r):
    """Colour of a vertex with weights (t, r): LIMIT at (0, 0), POLY_TRANSLATION at (1, 0),
    POLY at (1, 1), bilinear in between (r only matters where translation comes from the cage)."""
    lim, pt, poly = (PREVIEW_COLORS[k] for k in ('LIMIT', 'POLY_TRANSLATION', 'POLY'))
    cage = tuple((1.0 - r) * a + r * b for a, b in zip(pt, poly))
    return tuple((1.0 - t) * a + t * b for a, b in zip(lim, cage)) + (1.0,)


def classify(t, r, tolerance=1e-6):
    """The frame type name of (t, r), or 'MIXED' for a blend."""
    for name, (ft, fr) in FRAME_TYPES.items():
        if abs(t - ft) <= tolerance and abs(r - fr) <= tolerance:
            return name
    return 'MIXED'
