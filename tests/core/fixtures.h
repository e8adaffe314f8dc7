// Procedural test fixtures: cages and skins built in code (no binary fixtures).
#pragma once

#include <gtest/gtest.h>

#include <array>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include "ptframes/bind_table.h"
#include "ptframes/cage.h"
#include "ptframes/error.h"
#include "ptframes/limit_surface.h"
#include "ptframes/mesh_io.h"

namespace ptf::test {

/// Unit cube [-1,1]^3 as 6 quads (eight valence-3 extraordinary vertices).
Cage cube();
/// cube() with its four top edges infinitely sharp and one semi-sharp (2.5) bottom edge.
Cage creased_cube();
/// Regular open grid in the z=0 plane, nx by ny quads over [0,nx]x[0,ny] (boundary everywhere).
Cage grid(int nx, int ny);
/// Torus of nu by nv quads (every vertex regular, no boundary).
Cage torus(int nu, int nv, double R = 2.0, double r = 0.7);
/// A closed pyramid-like cage with a pentagon base and five triangles (n-gon + triangles).
Cage pentagon_pyramid();
/// A disk of one hexagon surrounded by quads and a valence-6 centre... : an n-gon fan of n
/// triangles around a centre vertex plus an outer ring of quads (high-valence vertex in the
/// middle).
Cage fan(int n);
/// Blender's UV sphere layout: `rings` - 1 vertex rings of `segments` vertices between two poles,
/// quads between rings and triangle fans at the poles (two valence-`segments` vertices).
Cage uv_sphere(int segments, int rings);
/// OpenSubdiv's catmark_val2_back2back in code: a triangle and a quad, each glued to its own
/// reverse (closed surfaces of zero volume whose vertices have valence 2; the limit folds over at
/// their rims, where derivatives vanish).
Cage back_to_back();
/// Non-manifold cages OpenSubdiv refines (its catmark_nonman_* shapes in small):
/// three quads on one edge, at 120 degrees to each other (a fin);
Cage fin();
/// two open square pyramids (four triangles each) touching at their apex (a bow-tie vertex);
Cage bow_tie();
/// a 2 by 1 grid whose second quad is wound the other way (inconsistent winding);
Cage flipped_grid();
/// a 2 by 2 grid with two faces that repeat a vertex: (c, a, c, b), a sliver standing on the
/// centre vertex c, and (p, p, q, q), collapsed onto the grid's edge p-q;
Cage repeated_vertex_faces();
/// the cube with a vertex no face uses.
Cage cube_with_loose_vertex();
/// The brow-furrow strip: a grid of nx by 2 quads in x/y whose middle row of vertices (y = 1) is
/// pushed down by `depth` along -z: a fold that deepens with depth.
Cage brow_strip(int nx, double depth);

/// Skin: a regular grid of points (nx+1)(ny+1) over a rectangle at height z, with quads as faces.
PolyMesh skin_grid(double x0, double x1, int nx, double y0, double y1, int ny, double z);
/// Random points in a box around the cage (bounding box grown by `margin` of its diagonal).
std::vector<float> random_points_around(const Cage& cage, size_t count, double margin,
                                        unsigned seed);

/// The tests' limit surface cache (a host owns one; the tests share this one).
LimitSurfaceCache& surfaces();
/// Binds a skin as a host does: the cage's limit surface first (from surfaces(), with
/// `surface`), then ptf::bind over it with the cage's positions as inputs.cage_positions.
BindTable bind_cage(const Cage& cage, Span<const float> skin, BindInputs inputs = {},
                    const BindOptions& options = {}, const LimitSurfaceOptions& surface = {});
/// The limit surface of a table: surfaces().get with its topology and options.
std::shared_ptr<const LimitSurface> surface_of(const BindTable& table);

/// Applies a rigid transform x -> R x + t to #P*3 points.
void apply_rigid(std::vector<float>& P, const double R[3][3], const double t[3]);
/// A random rotation (uniform quaternion) and translation in [-s, s]^3.
void random_rigid(std::mt19937& rng, double R[3][3], double t[3], double s);

double max_distance(const std::vector<float>& a, const std::vector<float>& b);

/// Expects `f` to throw ptf::Error with `code` and a message containing `text`.
template <class F>
void expect_error(F&& f, ErrorCode code, const std::string& text) {
  try {
    f();
    FAIL() << "no error thrown, expected: " << text;
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), code) << e.what();
    EXPECT_NE(std::string(e.what()).find(text), std::string::npos) << e.what();
  }
}

}  // namespace ptf::test
