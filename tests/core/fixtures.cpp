#include "fixtures.h"

#include <algorithm>
#include <cmath>

namespace ptf::test {

namespace {
Cage make(std::vector<float> P, std::vector<std::vector<int>> faces) {
  Cage c;
  c.positions = std::move(P);
  c.topology.vertex_count = static_cast<int>(c.positions.size() / 3);
  for (const auto& f : faces) {
    c.topology.face_sizes.push_back(static_cast<int>(f.size()));
    c.topology.face_vertices.insert(c.topology.face_vertices.end(), f.begin(), f.end());
  }
  return c;
}
}  // namespace

Cage cube() {
  return make({-1, -1, -1, 1, -1, -1, 1, 1, -1, -1, 1, -1, -1, -1, 1, 1, -1, 1, 1, 1, 1, -1, 1, 1},
              {{0, 3, 2, 1}, {4, 5, 6, 7}, {0, 1, 5, 4}, {1, 2, 6, 5}, {2, 3, 7, 6}, {3, 0, 4, 7}});
}

Cage creased_cube() {
  Cage c = cube();
  c.topology.edge_sharpness = {
      {4, 5, 10.f}, {5, 6, 10.f}, {6, 7, 10.f}, {7, 4, 10.f}, {0, 1, 2.5f}};
  return c;
}

Cage grid(int nx, int ny) {
  std::vector<float> P;
  std::vector<std::vector<int>> F;
  for (int j = 0; j <= ny; ++j)
    for (int i = 0; i <= nx; ++i) P.insert(P.end(), {float(i), float(j), 0.f});
  for (int j = 0; j < ny; ++j)
    for (int i = 0; i < nx; ++i) {
      const int a = j * (nx + 1) + i;
      F.push_back({a, a + 1, a + nx + 2, a + nx + 1});
    }
  return make(P, F);
}

Cage torus(int nu, int nv, double R, double r) {
  std::vector<float> P;
  std::vector<std::vector<int>> F;
  for (int j = 0; j < nv; ++j)
    for (int i = 0; i < nu; ++i) {
      const double a = 2 * M_PI * i / nu, b = 2 * M_PI * j / nv;
      P.insert(P.end(), {float((R + r * std::cos(b)) * std::cos(a)),
                         float((R + r * std::cos(b)) * std::sin(a)), float(r * std::sin(b))});
    }
  for (int j = 0; j < nv; ++j)
    for (int i = 0; i < nu; ++i) {
      const int i1 = (i + 1) % nu, j1 = (j + 1) % nv;
      F.push_back({j * nu + i, j * nu + i1, j1 * nu + i1, j1 * nu + i});
    }
  return make(P, F);
}

Cage pentagon_pyramid() {
  std::vector<float> P;
  for (int k = 0; k < 5; ++k) {
    const double a = 2 * M_PI * k / 5;
    P.insert(P.end(), {float(std::cos(a)), float(std::sin(a)), 0.f});
  }
  P.insert(P.end(), {0.f, 0.f, 1.2f});
  std::vector<std::vector<int>> F = {{4, 3, 2, 1, 0}};  // base seen from below
  for (int k = 0; k < 5; ++k) F.push_back({k, (k + 1) % 5, 5});
  return make(P, F);
}

Cage fan(int n) {
  std::vector<float> P = {0.f, 0.f, 0.3f};
  std::vector<std::vector<int>> F;
  for (int k = 0; k < n; ++k) {
    const double a = 2 * M_PI * k / n;
    P.insert(P.end(), {float(std::cos(a)), float(std::sin(a)), 0.f});
  }
  for (int k = 0; k < n; ++k) {
    const double a = 2 * M_PI * (k + 0.5) / n;
    P.insert(P.end(), {float(2 * std::cos(a)), float(2 * std::sin(a)), -0.2f});
  }
  for (int k = 0; k < n; ++k) F.push_back({0, 1 + k, 1 + (k + 1) % n});
  for (int k = 0; k < n; ++k) F.push_back({1 + (k + 1) % n, 1 + k, 1 + n + k});  // outer triangles
  return make(P, F);
}

Cage uv_sphere(int segments, int rings) {
  std::vector<float> P = {0.f, 0.f, 1.f};
  for (int j = 1; j < rings; ++j)
    for (int i = 0; i < segments; ++i) {
      const double polar = M_PI * j / rings, a = 2 * M_PI * i / segments;
      P.insert(P.end(), {float(std::sin(polar) * std::cos(a)), float(std::sin(polar) * std::sin(a)),
                         float(std::cos(polar))});
    }
  P.insert(P.end(), {0.f, 0.f, -1.f});
  const int south = static_cast<int>(P.size() / 3) - 1;
  auto ring = [&](int j, int i) { return 1 + (j - 1) * segments + i % segments; };
  std::vector<std::vector<int>> F;
  for (int i = 0; i < segments; ++i) F.push_back({0, ring(1, i), ring(1, i + 1)});
  for (int j = 1; j < rings - 1; ++j)
    for (int i = 0; i < segments; ++i)
      F.push_back({ring(j, i), ring(j + 1, i), ring(j + 1, i + 1), ring(j, i + 1)});
  for (int i = 0; i < segments; ++i)
    F.push_back({ring(rings - 1, i + 1), ring(rings - 1, i), south});
  return make(P, F);
}

Cage back_to_back() {
  return make({-0.9f, 0, 0.1f, -0.1f, 0, 0.1f, -0.5f, 0, 0.9f,                  // triangle
               0.1f,  0, 0.1f, 0.9f,  0, 0.1f, 0.9f,  0, 0.9f, 0.1f, 0, 0.9f},  // quad
              {{0, 1, 2}, {2, 1, 0}, {3, 4, 5, 6}, {6, 5, 4, 3}});
}

Cage fin() {
  std::vector<float> P = {0, 0, 0, 1, 0, 0};
  std::vector<std::vector<int>> F;
  for (int k = 0; k < 3; ++k) {
    const double a = 2 * M_PI * k / 3;
    const float y = float(std::cos(a)), z = float(std::sin(a));
    P.insert(P.end(), {0, y, z, 1, y, z});
    F.push_back({0, 1, 3 + 2 * k, 2 + 2 * k});
  }
  return make(P, F);
}

Cage bow_tie() {
  std::vector<float> P = {0, 0, 0};
  std::vector<std::vector<int>> F;
  for (int side = 0; side < 2; ++side) {
    const float z = side == 0 ? -1.f : 1.f;
    const int first = static_cast<int>(P.size() / 3);
    for (int k = 0; k < 4; ++k) {
      const double a = M_PI / 2 * k + 0.3 * side;
      P.insert(P.end(), {float(std::cos(a)), float(std::sin(a)), z});
    }
    for (int k = 0; k < 4; ++k) {
      const int a = first + k, b = first + (k + 1) % 4;
      F.push_back(side == 0 ? std::vector<int>{0, b, a} : std::vector<int>{0, a, b});
    }
  }
  return make(P, F);
}

Cage flipped_grid() {
  Cage c = grid(2, 1);
  std::reverse(c.topology.face_vertices.begin() + 4, c.topology.face_vertices.end());
  return c;
}

Cage repeated_vertex_faces() {
  Cage c = grid(2, 2);  // vertices 0..8, centre 4
  c.positions.insert(c.positions.end(), {0.6f, 1.3f, 0.8f, 1.4f, 0.7f, 0.8f});  // 9, 10
  c.topology.vertex_count = 11;
  c.topology.face_sizes.insert(c.topology.face_sizes.end(), {4, 4});
  c.topology.face_vertices.insert(c.topology.face_vertices.end(), {4, 9, 4, 10, 0, 0, 1, 1});
  return c;
}

Cage cube_with_loose_vertex() {
  Cage c = cube();
  c.positions.insert(c.positions.end(), {3.f, 0.5f, 0.5f});
  ++c.topology.vertex_count;
  return c;
}

Cage brow_strip(int nx, double depth) {
  Cage c = grid(nx, 2);
  // Middle row (y = 1) forms the furrow; lift the outer rows slightly so it reads as a brow.
  for (int i = 0; i <= nx; ++i) {
    const double ramp = std::sin(M_PI * i / nx);  // deepest in the middle, 0 at the ends
    c.positions[3 * ((nx + 1) + i) + 2] -= float(depth * ramp);
  }
  return c;
}

PolyMesh skin_grid(double x0, double x1, int nx, double y0, double y1, int ny, double z) {
  PolyMesh m;
  for (int j = 0; j <= ny; ++j)
    for (int i = 0; i <= nx; ++i)
      m.positions.insert(m.positions.end(), {float(x0 + (x1 - x0) * i / nx),
                                             float(y0 + (y1 - y0) * j / ny), float(z)});
  for (int j = 0; j < ny; ++j)
    for (int i = 0; i < nx; ++i) {
      const int a = j * (nx + 1) + i;
      m.face_sizes.push_back(4);
      m.face_vertices.insert(m.face_vertices.end(), {a, a + 1, a + nx + 2, a + nx + 1});
    }
  return m;
}

std::vector<float> random_points_around(const Cage& cage, size_t count, double margin,
                                        unsigned seed) {
  double lo[3] = {1e300, 1e300, 1e300}, hi[3] = {-1e300, -1e300, -1e300};
  for (size_t i = 0; i < cage.positions.size(); ++i) {
    lo[i % 3] = std::min(lo[i % 3], double(cage.positions[i]));
    hi[i % 3] = std::max(hi[i % 3], double(cage.positions[i]));
  }
  const double diag = bounding_box_diagonal(cage.positions.data(), cage.positions.size() / 3);
  std::mt19937 rng(seed);
  std::vector<float> P(3 * count);
  for (size_t i = 0; i < P.size(); ++i) {
    std::uniform_real_distribution<double> d(lo[i % 3] - margin * diag, hi[i % 3] + margin * diag);
    P[i] = float(d(rng));
  }
  return P;
}

void apply_rigid(std::vector<float>& P, const double R[3][3], const double t[3]) {
  for (size_t i = 0; i + 2 < P.size(); i += 3) {
    const double x[3] = {P[i], P[i + 1], P[i + 2]};
    for (int r = 0; r < 3; ++r)
      P[i + r] = float(R[r][0] * x[0] + R[r][1] * x[1] + R[r][2] * x[2] + t[r]);
  }
}

void random_rigid(std::mt19937& rng, double R[3][3], double t[3], double s) {
  std::normal_distribution<double> g;
  double q[4], n = 0;
  for (double& x : q) n += (x = g(rng)) * x;
  n = std::sqrt(n);
  for (double& x : q) x /= n;
  const double w = q[0], x = q[1], y = q[2], z = q[3];
  const double M[3][3] = {{1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)},
                          {2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)},
                          {2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)}};
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) R[r][c] = M[r][c];
  std::uniform_real_distribution<double> u(-s, s);
  for (int k = 0; k < 3; ++k) t[k] = u(rng);
}

double max_distance(const std::vector<float>& a, const std::vector<float>& b) {
  double m = 0;
  for (size_t i = 0; i + 2 < a.size() && i + 2 < b.size(); i += 3) {
    const double d[3] = {double(a[i]) - b[i], double(a[i + 1]) - b[i + 1],
                         double(a[i + 2]) - b[i + 2]};
    m = std::max(m, std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]));
  }
  return m;
}

LimitSurfaceCache& surfaces() {
  static LimitSurfaceCache cache;
  return cache;
}

BindTable bind_cage(const Cage& cage, Span<const float> skin, BindInputs inputs,
                    const BindOptions& options, const LimitSurfaceOptions& surface) {
  inputs.cage_positions = cage.positions;
  return bind(*surfaces().get(cage.topology, surface), skin, inputs, options);
}

std::shared_ptr<const LimitSurface> surface_of(const BindTable& table) {
  return surfaces().get(table.rest_cage().topology, table.surface_options());
}

}  // namespace ptf::test
