"""Real-shaped affector cages as plain geometry, no bpy: what riggers bind to (poles, triangles,
extraordinary vertices, open boundaries), not tori. Shared by the core benchmark (through OBJ files
written by scripts/benchmark_cages.py) and the in-Blender benchmark, so both measure the same cages.

Vertices are (x, y, z) tuples, faces tuples of 0-based vertex indices, counter-clockwise seen from
outside.

- body_cage(): a quad-dominant "torso" tube, 716 quads with 84 extraordinary vertices (42 of
  valence 3, 42 of valence 5: edge rotations of a regular grid, as where edge loops of a character
  cage meet) and three open boundaries (the two ends of the tube and a hole cut in its side).
- uv_sphere(): Blender's UV sphere layout (64 segments x 32 rings: triangle fans around two
  valence-64 poles).
"""
import math
import random


def _tube(segments, rings, radius_at):
    """An open tube along z: rings + 1 vertex rings of `segments` vertices, radius_at(t, a) with t
    in [0, 1] along the tube and a the angle. Returns verts and the quad grid as cells[(i, j)]."""
    verts = []
    for j in range(rings + 1):
        t = j / rings
        for i in range(segments):
            a = 2 * math.pi * i / segments
            r = radius_at(t, a)
            verts.append((r * math.cos(a), r * math.sin(a), 3.0 * t))
    cells = {}
    for j in range(rings):
        for i in range(segments):
            i1 = (i + 1) % segments
            cells[(i, j)] = [j * segments + i, j * segments + i1, (j + 1) * segments + i1,
                             (j + 1) * segments + i]
    return verts, cells


def _rotate_edge(cells, c0, c1):
    """Rotates the edge shared by cells c0 = (i, j) and c1 = (i + 1, j) of the tube grid: the
    hexagon they span is split along the other diagonal. The two shared-edge vertices lose an edge
    (valence 3), the two diagonal ones gain one (valence 5)."""
    v00, v10, v11, v01 = cells[c0]
    _, v20, v21, _ = cells[c1]
    cells[c0] = [v20, v21, v11, v01]
    cells[c1] = [v01, v00, v10, v20]


def body_cage(segments=30, rings=24, rotations=21, seed=7):
    """The torso tube (see the module doc): 716 quads, 84 extraordinary vertices, 3 boundaries."""

    def radius(t, a):
        # Chest, waist and hips, slightly flattened front to back.
        r = 1.0 + 0.18 * math.sin(2.5 * math.pi * t) + 0.08 * math.cos(5.0 * math.pi * t)
        return r * (1.0 - 0.15 * math.sin(a) ** 2)

    verts, cells = _tube(segments, rings, radius)
    # Edge rotations at random places, no two sharing a cell or a vertex (so every changed vertex
    # has valence 3 or 5), away from the tube's ends.
    rng = random.Random(seed)
    taken = set()
    done = 0
    for _ in range(100000):
        if done == rotations:
            break
        i, j = rng.randrange(segments), rng.randrange(2, rings - 2)
        around = {((i + di) % segments, j + dj) for di in range(-1, 3) for dj in range(-1, 2)}
        if around & taken:
            continue
        taken |= around
        _rotate_edge(cells, (i, j), ((i + 1) % segments, j))
        done += 1
    if done != rotations:
        raise ValueError("no room for %d edge rotations on a %d x %d tube" % (rotations, segments, rings))
    # A hole in the side (2 x 2 cells removed where no rotation is near): the third boundary.
    for j in range(rings // 2, rings - 3):
        free = [i for i in range(segments)
                if not {((i + di) % segments, j + dj)
                        for di in range(-1, 3) for dj in range(-1, 3)} & taken]
        if free:
            for di in (0, 1):
                for dj in (0, 1):
                    del cells[((free[0] + di) % segments, j + dj)]
            break
    faces = [tuple(cells[k]) for k in sorted(cells, key=lambda c: (c[1], c[0]))]
    return _relax(verts, faces, radius), faces


def _relax(verts, faces, radius, iterations=8):
    """Evens out the quads an edge rotation skewed (they would be concave): every interior vertex
    moves to the mean of its neighbours, back onto the tube's surface, a few times; vertices of
    the tube's two end rings stay."""
    neighbours = [set() for _ in verts]
    for f in faces:
        for k in range(len(f)):
            a, b = f[k], f[(k + 1) % len(f)]
            neighbours[a].add(b)
            neighbours[b].add(a)
    z_max = max(v[2] for v in verts)
    verts = list(verts)
    for _ in range(iterations):
        moved = []
        for i, v in enumerate(verts):
            if v[2] <= 0.0 or v[2] >= z_max or not neighbours[i]:
                moved.append(v)
                continue
            n = len(neighbours[i])
            x = sum(verts[j][0] for j in neighbours[i]) / n
            y = sum(verts[j][1] for j in neighbours[i]) / n
            z = sum(verts[j][2] for j in neighbours[i]) / n
            a = math.atan2(y, x)
            r = radius(z / z_max, a)
            moved.append((r * math.cos(a), r * math.sin(a), z))
        verts = moved
    return verts


def uv_sphere(segments=64, rings=32, radius=1.0):
    """Blender's UV sphere: vertex rings between the poles, quads between rings, triangle fans at
    the two poles (valence `segments`)."""
    verts = [(0.0, 0.0, radius)]
    for j in range(1, rings):
        polar = math.pi * j / rings
        for i in range(segments):
            a = 2 * math.pi * i / segments
            verts.append((radius * math.sin(polar) * math.cos(a),
                          radius * math.sin(polar) * math.sin(a), radius * math.cos(polar)))
    verts.append((0.0, 0.0, -radius))
    south = len(verts) - 1

    def ring(j, i):  # vertex i of ring j (1 .. rings - 1)
        return 1 + (j - 1) * segments + i % segments

    faces = [(0, ring(1, i), ring(1, i + 1)) for i in range(segments)]
    for j in range(1, rings - 1):
        for i in range(segments):
            faces.append((ring(j, i), ring(j + 1, i), ring(j + 1, i + 1), ring(j, i + 1)))
    faces += [(ring(rings - 1, i + 1), ring(rings - 1, i), south) for i in range(segments)]
    return verts, faces


def valence_histogram(verts, faces):
    """{valence: count} over vertices used by faces (edges counted once)."""
    edges = set()
    for f in faces:
        for k in range(len(f)):
            a, b = f[k], f[(k + 1) % len(f)]
            edges.add((min(a, b), max(a, b)))
    valence = {}
    for a, b in edges:
        valence[a] = valence.get(a, 0) + 1
        valence[b] = valence.get(b, 0) + 1
    hist = {}
    for v in valence.values():
        hist[v] = hist.get(v, 0) + 1
    return hist


def write_obj(path, verts, faces, tags=()):
    """Writes an OBJ (1-based faces) through a temporary file renamed over `path`; `tags` are
    OpenSubdiv shape-file lines such as "t crease 2/1/0 4 5 10"."""
    import os
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        for v in verts:
            f.write("v %.9g %.9g %.9g\n" % tuple(v))
        for face in faces:
            f.write("f " + " ".join(str(k + 1) for k in face) + "\n")
        for t in tags:
            f.write(t + "\n")
    os.replace(tmp, path)
