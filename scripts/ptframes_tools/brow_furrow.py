"""The memo's brow-furrow setup (Figure 1) as plain geometry, no bpy: a cage strip whose middle
row sinks into a fold, and a skin grid above it. Shared by scripts/brow_furrow_scene.py (OBJ files),
the demo, the regression scenes and the Blender tests, so they all bind the same shapes.

Vertices are (x, y, z) tuples, faces tuples of vertex indices, counter-clockwise seen from +Z.
"""
import math


def grid_faces(nx, ny):
    """Quads of an (nx + 1) x (ny + 1) vertex grid, row by row."""
    faces = []
    for j in range(ny):
        for i in range(nx):
            a = j * (nx + 1) + i
            faces.append((a, a + 1, a + nx + 2, a + nx + 1))
    return faces


def furrow_strip(nx, depth):
    """The cage: nx x 2 quads over [0, nx] x [0, 2], the middle row sunk by depth * sin(pi x / nx)
    (deepest in the middle)."""
    verts = [(float(i), float(j), -depth * math.sin(math.pi * i / nx) if j == 1 else 0.0)
             for j in range(3) for i in range(nx + 1)]
    return verts, grid_faces(nx, 2)


def grid(x0, x1, nx, y0, y1, ny, z):
    """A flat grid of nx x ny quads over [x0, x1] x [y0, y1] at height z (the skin)."""
    verts = [(x0 + (x1 - x0) * i / nx, y0 + (y1 - y0) * j / ny, z)
             for j in range(ny + 1) for i in range(nx + 1)]
    return verts, grid_faces(nx, ny)
