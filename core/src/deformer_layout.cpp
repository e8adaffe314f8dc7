// Building a Deformer's runtime cache from a binding (deformer_state.h): the patches its vertices
// lie on and their points, which patches' vertices are evaluated from per-vertex stencils instead
// (choose_stencil_patches), the slots and groups the kernel runs over, the stencil weights, and
// the rest frames and offsets.
#include <tbb/blocked_range.h>
#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <functional>
#include <iterator>

#include "deformer_state.h"
#include "vec.h"

namespace ptf {

using detail::quat_from_matrix;

namespace {

/// Local numbering of the items (cage vertices, patch points) one group touches (a stamp per item
/// says whether it is numbered in the current group), so that nothing is cleared or sorted per
/// vertex.
struct SupportScratch {
  std::vector<uint32_t> stamp;  ///< #items
  std::vector<int> local;       ///< #items local index while stamped
  std::vector<int> vertices;    ///< local index -> item
  uint32_t current = 0;
  void start(size_t items) {
    if (stamp.size() != items) stamp.assign(items, 0), local.assign(items, 0);
    if (++current == 0) std::fill(stamp.begin(), stamp.end(), 0), current = 1;
    vertices.clear();
  }
  /// The local index of item v, numbering it if new.
  int index(int v) {
    const size_t i = static_cast<size_t>(v);
    if (stamp[i] != current) {
      stamp[i] = current;
      local[i] = static_cast<int>(vertices.size());
      vertices.push_back(v);
    }
    return local[i];
  }
};

}  // namespace

void DeformerState::build_slots(const BindTable& t, const std::vector<int>& vertex_patch,
                                const std::vector<char>& patch_in_stencils) {
  // Counting sort of the bound vertices by patch (stable: skin order within a patch), then
  // kLanes slots per group; vertices of stencil patches are grouped by ptex face afterwards.
  const size_t n = vertex_patch.size(), np = patches.size();
  std::vector<size_t> first(np + 1, 0);
  for (size_t i = 0; i < n; ++i)
    if (vertex_patch[i] >= 0) ++first[static_cast<size_t>(vertex_patch[i]) + 1];
  for (size_t p = 0; p < np; ++p) first[p + 1] += first[p];
  std::vector<int32_t> sorted(first[np]);
  {
    std::vector<size_t> next(first.begin(), first.end() - 1);
    for (size_t i = 0; i < n; ++i) {
      if (vertex_patch[i] < 0)
        unbound.push_back(static_cast<int32_t>(i));
      else
        sorted[next[static_cast<size_t>(vertex_patch[i])]++] = static_cast<int32_t>(i);
    }
  }
  // Groups of one patch, full where the patch has the vertices; a remainder of fewer than
  // kMixedBelow vertices (all of a patch on a sparse skin or a deep isolated patch) goes into mixed
  // groups in patch order instead, whose lanes gather their own control points: a mixed lane costs
  // about what a third of a one-patch group does (measured), so this keeps every group at least
  // that full.
  constexpr size_t kMixedBelow = 3;
  // A patch's groups start at an even index, two by two (a kernel may run groups 2k and 2k + 1 of
  // one patch as one pair: deform_kernel.h); a patch's odd group out follows all pairs.
  struct PatchGroup {
    int patch;
    size_t begin;
    int count;
  };
  // The blocks' groups are built in parallel, each into its own arrays (stencil group indices
  // local to the block), then concatenated in block order: the same layout as one serial pass.
  struct BlockSlots {
    std::vector<kernel::Group> groups;
    std::vector<int32_t> slot_vertex, slot_patch;
    std::vector<float> slot_u, slot_v;
    std::vector<kernel::StencilGroup> stencil_groups;
  };
  const size_t nblocks = block_patch_begin.size() - 1;
  std::vector<BlockSlots> built(nblocks);
  tbb::parallel_for(size_t{0}, nblocks, [&](size_t b) {
    BlockSlots& out = built[b];
    auto add_group = [&](int patch, const int32_t* members, int count, int stencil = -1) {
      out.groups.push_back({patch, count, stencil});
      for (int l = 0; l < kernel::kLanes; ++l) {
        const int32_t i = members[l < count ? l : 0];
        const BoundLocation& loc = t.locations()[static_cast<size_t>(i)];
        out.slot_vertex.push_back(i);
        out.slot_patch.push_back(vertex_patch[static_cast<size_t>(i)]);
        out.slot_u.push_back(loc.u);
        out.slot_v.push_back(loc.v);
      }
    };
    std::vector<PatchGroup> odd_out, own;
    std::vector<int32_t> rest_of_patches;
    std::vector<int32_t> in_stencils;  // by patch; sorted by ptex face below
    SupportScratch support;
    for (size_t p = block_patch_begin[b]; p < block_patch_begin[b + 1]; ++p) {
      size_t k = first[p];
      if (patch_in_stencils[p]) {
        in_stencils.insert(in_stencils.end(), sorted.begin() + static_cast<std::ptrdiff_t>(k),
                           sorted.begin() + static_cast<std::ptrdiff_t>(first[p + 1]));
        continue;
      }
      own.clear();
      for (; k + kernel::kLanes <= first[p + 1]; k += kernel::kLanes)
        own.push_back({static_cast<int>(p), k, kernel::kLanes});
      if (first[p + 1] - k >= kMixedBelow)
        own.push_back({static_cast<int>(p), k, static_cast<int>(first[p + 1] - k)});
      else
        rest_of_patches.insert(rest_of_patches.end(),
                               sorted.begin() + static_cast<std::ptrdiff_t>(k),
                               sorted.begin() + static_cast<std::ptrdiff_t>(first[p + 1]));
      if (own.size() % 2 != 0) {
        odd_out.push_back(own.back());
        own.pop_back();
      }
      for (const PatchGroup& o : own) add_group(o.patch, &sorted[o.begin], o.count);
    }
    for (const PatchGroup& o : odd_out) add_group(o.patch, &sorted[o.begin], o.count);
    for (size_t k = 0; k < rest_of_patches.size(); k += kernel::kLanes)
      add_group(-1, &rest_of_patches[k],
                static_cast<int>(std::min<size_t>(kernel::kLanes, rest_of_patches.size() - k)));
    // Stencil groups: the vertices of each ptex face in skin order, in groups of their face (its
    // cage sub-quad and most of the support are shared), except that a face's first vertices fill
    // the group the previous face left open when their supports share enough (the union at most
    // kShared of the sum): around a pole a face holds a few vertices, and its neighbours' supports
    // are the same ring, so fuller groups read fewer weights (each group's rows cover all its
    // lanes) and the cage sub-quads per lane instead (StencilGroup::quad = -1).
    std::stable_sort(in_stencils.begin(), in_stencils.end(), [&](int32_t a, int32_t c) {
      return t.locations()[static_cast<size_t>(a)].ptex_face <
             t.locations()[static_cast<size_t>(c)].ptex_face;
    });
    constexpr double kShared = 0.75;
    // The cage vertices the stencils of lanes `members` read, sorted.
    std::vector<int> seen_patches;
    auto support_of = [&](const int32_t* members, size_t count, std::vector<int>& out) {
      support.start(static_cast<size_t>(surface_impl(*surface).cage_vertices));
      // Each patch once: the vertices of a face run mostly share a few patches.
      seen_patches.clear();
      for (size_t l = 0; l < count; ++l) {
        const int patch = vertex_patch[static_cast<size_t>(members[l])];
        if (std::find(seen_patches.begin(), seen_patches.end(), patch) != seen_patches.end())
          continue;
        seen_patches.push_back(patch);
        const PatchInfo& pi = patches[static_cast<size_t>(patch)];
        const int* cvs = &patch_cvs[static_cast<size_t>(pi.compact_offset)];
        for (int k = 0; k < pi.ncv; ++k) {
          const ControlStencils::Stencil cs = point_stencil(cvs[k]);
          for (int e = 0; e < cs.size; ++e) support.index(cs.vertex[e]);
        }
      }
      out.assign(support.vertices.begin(), support.vertices.end());
      std::sort(out.begin(), out.end());
    };
    std::vector<int32_t> open;  // the open group's lanes
    std::vector<int> open_support, run_support, merged;
    bool open_one_face = true;
    auto close_open = [&] {
      if (open.empty()) return;
      kernel::StencilGroup sg;
      sg.quad = open_one_face
                    ? patches[static_cast<size_t>(vertex_patch[static_cast<size_t>(open[0])])].quad
                    : -1;
      add_group(-1, open.data(), static_cast<int>(open.size()),
                static_cast<int>(out.stencil_groups.size()));
      out.stencil_groups.push_back(sg);
      open.clear();
    };
    for (size_t k = 0; k < in_stencils.size();) {
      const int ptex = t.locations()[static_cast<size_t>(in_stencils[k])].ptex_face;
      size_t e = k;
      while (e < in_stencils.size() &&
             t.locations()[static_cast<size_t>(in_stencils[e])].ptex_face == ptex)
        ++e;
      support_of(&in_stencils[k], e - k, run_support);
      // The face's first vertices fill the open group when the supports overlap enough.
      if (!open.empty()) {
        merged.clear();
        std::set_union(open_support.begin(), open_support.end(), run_support.begin(),
                       run_support.end(), std::back_inserter(merged));
        if (double(merged.size()) <= kShared * double(open_support.size() + run_support.size())) {
          const size_t take = std::min(e - k, kernel::kLanes - open.size());
          open.insert(open.end(), in_stencils.begin() + static_cast<std::ptrdiff_t>(k),
                      in_stencils.begin() + static_cast<std::ptrdiff_t>(k + take));
          open_support.swap(merged);
          open_one_face = false;
          k += take;
          if (open.size() == kernel::kLanes) close_open();
        } else {
          close_open();
        }
      }
      // The rest in groups of this face.
      while (k < e) {
        close_open();
        const size_t take = std::min(e - k, size_t{kernel::kLanes});
        open.assign(in_stencils.begin() + static_cast<std::ptrdiff_t>(k),
                    in_stencils.begin() + static_cast<std::ptrdiff_t>(k + take));
        open_support = run_support;
        open_one_face = true;
        k += take;
        if (open.size() == kernel::kLanes) close_open();
      }
    }
    close_open();
    // The next block starts at an even group: an empty one (lanes copying a vertex of this
    // block, none valid, nothing written) where this one's count is odd.
    if (out.groups.size() % 2 != 0) {
      const int32_t member = out.slot_vertex.back();
      add_group(-1, &member, 0);
    }
  });
  block_group_begin.assign(1, 0);
  for (const BlockSlots& bs : built) {
    const int stencil_base = static_cast<int>(stencil_groups.size());
    for (kernel::Group g : bs.groups) {
      if (g.stencil >= 0) g.stencil += stencil_base;
      groups.push_back(g);
    }
    stencil_groups.insert(stencil_groups.end(), bs.stencil_groups.begin(), bs.stencil_groups.end());
    slot_vertex.insert(slot_vertex.end(), bs.slot_vertex.begin(), bs.slot_vertex.end());
    slot_patch.insert(slot_patch.end(), bs.slot_patch.begin(), bs.slot_patch.end());
    slot_u.insert(slot_u.end(), bs.slot_u.begin(), bs.slot_u.end());
    slot_v.insert(slot_v.end(), bs.slot_v.begin(), bs.slot_v.end());
    block_group_begin.push_back(groups.size());
  }
  const size_t nslots = slot_vertex.size();
  rest.resize(kernel::kRestPlanes * nslots);
  bind_offsets.resize(kernel::kOffsetPlanes * nslots);
}

void DeformerState::build_stencil_weights() {
  // Per group: each lane's limit position and derivative weights over cage vertices (basis of its
  // patch times the stencils of the patch's points, in double), accumulated on the support the
  // lanes share; then the support sorted by cage vertex and the weights stored relative to its
  // first vertex. Two passes in parallel: the supports' sizes, which place every group in the
  // final arrays, then the weights written there (built per group and concatenated, they took
  // their size in fresh memory twice, once in a serial copy).
  // The group of each stencil group (a block's stencil groups follow its other groups).
  std::vector<size_t> group_of(stencil_groups.size());
  for (size_t g = 0; g < groups.size(); ++g)
    if (groups[g].stencil >= 0) group_of[static_cast<size_t>(groups[g].stencil)] = g;
  const LimitSurfaceImpl& S = surface_impl(*surface);
  const size_t cage_vertices = static_cast<size_t>(S.cage_vertices);
  // The lanes' basis weights are first summed per patch point (the group's lanes lie on one or a
  // few neighbouring patches, which share most of their points), then each point's stencil is
  // applied once for all lanes: kLanes * 3 weights per stencil entry in one vectorisable loop,
  // where applying it lane by lane repeated the lookups up to kLanes times.
  struct Scratch {
    SupportScratch cage;        ///< the group's support (cage vertices)
    SupportScratch points;      ///< the group's patch points (compact numbering)
    std::vector<double> acc;    ///< support index * kRow + component * kLanes + lane
    std::vector<double> W;      ///< point index * kRow + component * kLanes + lane
    std::vector<int32_t> rows;  ///< a point's stencil entries' support indices
    std::vector<int> order;
  };
  constexpr size_t kRow = 3 * static_cast<size_t>(kernel::kLanes);  // P, Du, Dv per lane
  constexpr size_t kL = kernel::kLanes;
  tbb::enumerable_thread_specific<Scratch> scratch;
  // The group's support in sc.cage (and its lanes' weights in sc.acc when `weights`).
  auto gather = [&](size_t sgi, Scratch& sc, bool weights) {
    const size_t slot0 = kL * group_of[sgi];
    sc.cage.start(cage_vertices);
    sc.points.start(points.size());
    sc.acc.clear();
    sc.W.clear();
    for (int l = 0; l < kernel::kLanes; ++l) {
      const VertexSite site = this->site(slot0 + static_cast<size_t>(l));
      const PatchInfo& pi = patches[static_cast<size_t>(site.patch)];
      const int* cvs = &patch_cvs[static_cast<size_t>(pi.compact_offset)];
      if (!weights) {
        for (int k = 0; k < pi.ncv; ++k) sc.points.index(cvs[k]);
        continue;
      }
      double wP[kMaxExactPoints], wDu[kMaxExactPoints], wDv[kMaxExactPoints];
      S.basis(pi.handle, double(site.u), double(site.v), wP, wDu, wDv);
      for (int k = 0; k < pi.ncv; ++k) {
        const size_t q = static_cast<size_t>(sc.points.index(cvs[k]));
        if (sc.W.size() < (q + 1) * kRow) sc.W.resize((q + 1) * kRow, 0.0);
        double* wq = &sc.W[q * kRow + static_cast<size_t>(l)];
        wq[0] += wP[k];
        wq[kL] += wDu[k];
        wq[2 * kL] += wDv[k];
      }
    }
    for (size_t q = 0; q < sc.points.vertices.size(); ++q) {
      const ControlStencils::Stencil cs = point_stencil(sc.points.vertices[q]);
      if (!weights) {
        for (int e = 0; e < cs.size; ++e) sc.cage.index(cs.vertex[e]);
        continue;
      }
      // The entries' support rows first, then the kernel's vector build carries the point's
      // row to them (kernel::StencilRowsFn: 1.7 ms of a 10.9 ms Deformer build on the UV sphere
      // at 40k in doubles two at a time).
      sc.rows.resize(static_cast<size_t>(cs.size));
      for (int e = 0; e < cs.size; ++e)
        sc.rows[static_cast<size_t>(e)] = sc.cage.index(cs.vertex[e]);
      if (sc.acc.size() < sc.cage.vertices.size() * kRow)
        sc.acc.resize(sc.cage.vertices.size() * kRow, 0.0);
      kern->stencil_rows(&sc.W[q * kRow], cs.weight, sc.rows.data(), cs.size, sc.acc.data());
    }
  };
  const size_t ngroups = stencil_groups.size();
  tbb::parallel_for(tbb::blocked_range<size_t>(0, ngroups, 16),
                    [&](const tbb::blocked_range<size_t>& r) {
                      Scratch& sc = scratch.local();
                      for (size_t sgi = r.begin(); sgi < r.end(); ++sgi) {
                        gather(sgi, sc, false);
                        stencil_groups[sgi].size = static_cast<int>(sc.cage.vertices.size());
                      }
                    });
  size_t support_total = 0, weight_total = 0;
  for (kernel::StencilGroup& sg : stencil_groups) {
    sg.support_begin = static_cast<int>(support_total);
    sg.weights = weight_total;
    support_total += static_cast<size_t>(sg.size);
    // support[0]'s weights are implied by the relative form (deform_kernel.h).
    weight_total += (static_cast<size_t>(sg.size) - 1) * kRow;
  }
  support_vertex.resize(support_total);
  stencil_weights.resize(weight_total);
  tbb::parallel_for(
      tbb::blocked_range<size_t>(0, ngroups, 16), [&](const tbb::blocked_range<size_t>& r) {
        Scratch& sc = scratch.local();
        for (size_t sgi = r.begin(); sgi < r.end(); ++sgi) {
          gather(sgi, sc, true);
          // Sorted by cage vertex: a group reads the cage in order.
          const std::vector<int>& support = sc.cage.vertices;
          sc.order.resize(support.size());
          for (size_t j = 0; j < sc.order.size(); ++j) sc.order[j] = static_cast<int>(j);
          std::sort(sc.order.begin(), sc.order.end(),
                    [&](int a, int b) { return support[size_t(a)] < support[size_t(b)]; });
          const kernel::StencilGroup& sg = stencil_groups[sgi];
          int32_t* sv = &support_vertex[static_cast<size_t>(sg.support_begin)];
          float* w = stencil_weights.data() + sg.weights;
          for (size_t j = 0; j < sc.order.size(); ++j) sv[j] = support[size_t(sc.order[j])];
          for (size_t j = 1; j < sc.order.size(); ++j)
            for (size_t k = 0; k < kRow; ++k)
              w[(j - 1) * kRow + k] = float(sc.acc[static_cast<size_t>(sc.order[j]) * kRow + k]);
        }
      });
}

namespace {

/// The bind-time skin's offsets of `slot` in its pure rest frame `frame`, into the planes.
void write_offsets(const RestFrames& rf, const float* skin, int frame, size_t slot, size_t S,
                   float* planes) {
  const float* rotation = frame / 2 == 0 ? rf.ql : rf.qc;
  const float* origin = frame % 2 == 0 ? rf.xl : rf.xc;
  float d[3], off[3];
  for (int c = 0; c < 3; ++c) d[c] = skin[c] - origin[c];
  detail::rotate_by_inverse(rotation, d, off);
  for (int c = 0; c < 3; ++c)
    planes[static_cast<size_t>(kernel::kOffLL + 3 * frame + c) * S + slot] = off[c];
}

}  // namespace

void DeformerState::ensure_offsets(int frame) const {
  std::call_once(offsets_once[frame], [&] {
    auto& self = const_cast<DeformerState&>(*this);  // the planes are a cache of rest data
    const size_t S = slot_count();
    tbb::parallel_for(
        tbb::blocked_range<size_t>(0, S, 1024), [&](const tbb::blocked_range<size_t>& r) {
          for (size_t slot = r.begin(); slot < r.end(); ++slot)
            write_offsets(rest_frames(slot), rest_skin + 3 * static_cast<size_t>(slot_vertex[slot]),
                          frame, slot, S, self.bind_offsets.data());
        });
    offsets_done[frame].store(true, std::memory_order_release);
  });
}

void DeformerState::build_rest_frames(const float* rest_cage, const float* rest_skin,
                                      unsigned offset_frames) {
  // Rest frames with the same kernels deform() uses, so the rest pose reproduces the input: the
  // vectorised frames where both are regular, the scalar rules (fallbacks included) elsewhere.
  CageState st;
  prepare(rest_cage, st);
  // The rest points of the stencil groups' patches as well: the rest verdicts read a vertex's
  // patch points (exact_basis), which otherwise computes them from their stencils for each of
  // the patch's vertices. The same sums in the same order, so the same values; the pose points
  // keep those prepare gave them.
  std::vector<char> is_pose(points.size(), 0);
  for (const int k : pose_cvs) is_pose[static_cast<size_t>(k)] = 1;
  tbb::parallel_for(tbb::blocked_range<size_t>(0, points.size(), 1024),
                    [&](const tbb::blocked_range<size_t>& r) {
                      for (size_t i = r.begin(); i < r.end(); ++i) {
                        if (is_pose[i]) continue;
                        const ControlStencils::Stencil cs = point_stencil(static_cast<int>(i));
                        double x[3] = {0, 0, 0};
                        for (int e = 0; e < cs.size; ++e)
                          for (int c = 0; c < 3; ++c)
                            x[c] += cs.weight[e] * double(rest_cage[3 * cs.vertex[e] + c]);
                        for (int c = 0; c < 3; ++c) st.cp[4 * i + static_cast<size_t>(c)] = x[c];
                      }
                    });
  st.all_points = true;
  // The regular patches' local point lengths once per patch instead of 16 square roots per vertex
  // in its rest verdict: the same values the verdict computed itself.
  st.local_lengths.resize(16 * static_cast<size_t>(regular_count));
  tbb::parallel_for(tbb::blocked_range<size_t>(0, static_cast<size_t>(regular_count), 256),
                    [&](const tbb::blocked_range<size_t>& r) {
                      for (size_t slot = r.begin(); slot < r.end(); ++slot)
                        for (size_t k = 0; k < 16; ++k) {
                          const float* local = &st.local_cvs[64 * slot + 4 * k];
                          const double d[3] = {local[0], local[1], local[2]};
                          st.local_lengths[16 * slot + k] = std::sqrt(detail::dot3(d, d));
                        }
                    });
  kernel::Pose pose{st.local_cvs.data(), st.origins.data(), st.corners.data(), rest_cage};
  // Each vertex's limit rule, from the rest pose (LimitRule); the kernel defers the lanes whose
  // rule is not kDirect.
  limit_rule.assign(slot_count(), kDirect);
  group_nondirect.assign(groups.size(), 0);
  group_cage_newell.assign(groups.size(), 0);
  tbb::parallel_for(
      tbb::blocked_range<size_t>(0, groups.size(), 256), [&](const tbb::blocked_range<size_t>& r) {
        for (size_t g = r.begin(); g < r.end(); ++g)
          for (int l = 0; l < kernel::kLanes; ++l) {
            const size_t slot = kernel::kLanes * g + static_cast<size_t>(l);
            // A padding lane holds a copy of lane 0's vertex: lane 0's verdicts.
            const bool padding = l > 0 && l >= groups[g].count;
            limit_rule[slot] =
                padding ? limit_rule[kernel::kLanes * g] : choose_limit_rule(*this, site(slot), st);
            const bool newell = padding ? (group_cage_newell[g] & 1u) != 0
                                        : choose_cage_newell(*this, site(slot), st);
            if (limit_rule[slot] != kDirect)
              group_nondirect[g] = static_cast<uint8_t>(group_nondirect[g] | 1u << l);
            if (newell) group_cage_newell[g] = static_cast<uint8_t>(group_cage_newell[g] | 1u << l);
          }
      });
  const kernel::Layout L = layout();
  constexpr size_t kChunk = 64;
  // Split in pairs of groups, as deform() splits them (kernel::FramesFn).
  const size_t ngroups = groups.size();
  tbb::parallel_for(
      tbb::blocked_range<size_t>(0, (ngroups + 1) / 2, kChunk / 2),
      [&](const tbb::blocked_range<size_t>& r) {
        std::vector<kernel::GroupFrames> frames(kChunk);
        const size_t end = std::min(ngroups, 2 * r.end());
        for (size_t g0 = 2 * r.begin(); g0 < end; g0 += kChunk) {
          const size_t g1 = std::min(end, g0 + kChunk);
          kern->frames(L, pose, g0, g1, frames.data());
          for (size_t g = g0; g < g1; ++g) {
            const kernel::GroupFrames& f = frames[g - g0];
            // Mixed groups clear limit_ok on Gregory lanes themselves.
            const bool regular = groups[g].patch < 0 ||
                                 kernel_patches[static_cast<size_t>(groups[g].patch)].regular >= 0;
            for (int l = 0; l < kernel::kLanes; ++l) {
              const size_t slot = kernel::kLanes * g + static_cast<size_t>(l);
              VertexFrames vf;
              if (regular && limit_rule[slot] == kDirect && !cage_by_newell(slot) &&
                  (f.limit_ok >> l & 1u) && (f.cage_ok >> l & 1u)) {
                for (int k = 0; k < 9; ++k) {
                  vf.Rl[k / 3][k % 3] = f.Rl[k][l];
                  vf.Rc[k / 3][k % 3] = f.Rc[k][l];
                }
                for (int c = 0; c < 3; ++c) {
                  vf.xl[c] = f.xl[c][l];
                  vf.xc[c] = f.xc[c][l];
                }
              } else {
                vertex_frames(*this, site(slot), st, limit_rule[slot], cage_by_newell(slot), vf);
              }
              RestFrames rf;
              quat_from_matrix(vf.Rl, rf.ql);
              quat_from_matrix(vf.Rc, rf.qc);
              std::memcpy(rf.xl, vf.xl, sizeof rf.xl);
              std::memcpy(rf.xc, vf.xc, sizeof rf.xc);
              set_rest_frames(slot, rf);
              // The bind-time skin's offsets in the pure rest frames asked for (deform_kernel.h).
              const float* skin = rest_skin + 3 * static_cast<size_t>(slot_vertex[slot]);
              for (int frame = 0; frame < 4; ++frame)
                if (offset_frames >> frame & 1u)
                  write_offsets(rf, skin, frame, slot, slot_count(), bind_offsets.data());
            }
          }
        }
      });
  for (int frame = 0; frame < 4; ++frame)
    if (offset_frames >> frame & 1u) {
      std::call_once(offsets_once[frame], [] {});
      offsets_done[frame].store(true, std::memory_order_release);
    }
}

namespace {

/// Which patches' vertices go into stencil groups (deform_kernel.h): those where evaluating each
/// vertex from weights over the cage (support size S per vertex) costs less than computing the
/// patch's control points every pose (the sum C of their stencil sizes). A patch with m vertices
/// goes there when m * S < C: deep patches around extraordinary vertices and along semi-sharp
/// creases hold a few vertices each but need 16 points of ~10 weights (~130 near a valence-64
/// pole); a regular patch of the cage (C = 16 = S) never does. Gregory patches always do (the
/// patch path evaluates them one vertex at a time).
std::vector<char> choose_stencil_patches(const DeformerState& m,
                                         const std::vector<int>& patch_vertices) {
  std::vector<char> out(m.patches.size(), 0);
  const size_t cage_vertices = static_cast<size_t>(surface_impl(*m.surface).cage_vertices);
  tbb::enumerable_thread_specific<SupportScratch> scratch;
  tbb::parallel_for(tbb::blocked_range<size_t>(0, m.patches.size(), 64),
                    [&](const tbb::blocked_range<size_t>& r) {
                      SupportScratch& sc = scratch.local();
                      for (size_t p = r.begin(); p < r.end(); ++p) {
                        const PatchInfo& pi = m.patches[p];
                        if (!pi.regular) {
                          out[p] = 1;
                          continue;
                        }
                        const int* cvs = &m.patch_cvs[static_cast<size_t>(pi.compact_offset)];
                        size_t cost = 0;
                        sc.start(cage_vertices);
                        for (int k = 0; k < pi.ncv; ++k) {
                          const ControlStencils::Stencil cs = m.point_stencil(cvs[k]);
                          cost += static_cast<size_t>(cs.size);
                          for (int e = 0; e < cs.size; ++e) sc.index(cs.vertex[e]);
                        }
                        const size_t size = sc.vertices.size();
                        out[p] = static_cast<size_t>(patch_vertices[p]) * size < cost;
                      }
                    });
  return out;
}

}  // namespace

void DeformerState::build(const BindTable& t) {
  std::vector<int> vertex_patch, patch_vertices;
  find_patches(t, vertex_patch, patch_vertices);
  const ControlStencils closure = number_points();
  const std::vector<char> in_stencils = choose_stencil_patches(*this, patch_vertices);
  const std::vector<char> per_pose = place_patches(in_stencils);
  build_slots(t, vertex_patch, in_stencils);
  build_stencil_weights();
  build_pose_stencils(per_pose, closure);
  // Quad faces' sub-quads are their corners (CageState prepares them without the general
  // n-gon rule: LimitSurface::cage_quad_corners).
  const LimitSurfaceImpl& S = surface_impl(*surface);
  quad_vertices.assign(S.ptex_to_face.size(), {-1, -1, -1, -1});
  for (size_t p = 0; p < S.ptex_to_face.size(); ++p) {
    const int f = S.ptex_to_face[p];
    if (S.topology.face_sizes[static_cast<size_t>(f)] != 4) continue;
    const int* fv = &S.topology.face_vertices[static_cast<size_t>(S.face_offset[f])];
    quad_vertices[p] = {fv[0], fv[1], fv[2], fv[3]};
  }
  // The binding's own pure frame type's offsets now (the modifier deforms with it next), the
  // others when a deform reads them; all four when its vertices do not share one pure type.
  const std::vector<float>& tw = t.translation_weights();
  const std::vector<float>& rw = t.rotation_weights();
  int own = tw.empty() ? -1 : pure_frame(tw[0], rw[0]);
  for (size_t i = 1; i < tw.size() && own >= 0; ++i)
    if (tw[i] != tw[0] || rw[i] != rw[0]) own = -1;
  rest_skin = t.rest_skin().data();
  build_rest_frames(t.rest_cage().positions.data(), rest_skin, own >= 0 ? 1u << own : 15u);
}

namespace {

/// Consecutive skin vertices the Deformer's blocks are made of (1536 bytes of output).
constexpr size_t kUnitVertices = 128;

/// Splits units into `nblocks` (a power of two) blocks by recursive bisection: each cut halves
/// the work, in the order of the key whose cut leaves the fewest patches read on both sides
/// (each block computes its patches' points and fills its groups apart). Which key cuts well
/// depends on how the skin was made: a unit is often a strip of the surface (an icosphere's
/// vertices of one level come ring by ring), and a cut across a strip puts its patches in both
/// halves. Ties go by unit index: the blocks depend on the binding alone.
///   unit_cost         #U work estimate of each unit
///   key               #U by 4 keys to order units by (find_patches: centre x, y, z, ptex face)
///   unit_patch_begin  #U+1 into unit_patches
///   unit_patches      each unit's distinct patches, < npatches
///   units, begin      out: the units block by block (each block's in unit order), #blocks+1
///                     into units (a block may be empty when few units carry the work)
void bisect_units(const std::vector<double>& unit_cost,
                  const std::vector<std::array<float, 4>>& key,
                  const std::vector<size_t>& unit_patch_begin, const std::vector<int>& unit_patches,
                  size_t npatches, size_t nblocks, std::vector<uint32_t>& units,
                  std::vector<size_t>& begin) {
  const size_t nunits = unit_cost.size();
  units.resize(nunits);
  for (size_t u = 0; u < nunits; ++u) units[u] = static_cast<uint32_t>(u);
  std::vector<size_t> ends;  // each block's end in units, in block order
  std::vector<uint8_t> side(npatches, 0);
  std::vector<int> marked;
  std::vector<uint32_t> order, best_order;
  auto for_unit = [&](uint32_t u, auto&& fn) {
    for (size_t k = unit_patch_begin[u]; k < unit_patch_begin[u + 1]; ++k) fn(unit_patches[k]);
  };
  auto bisect = [&](auto&& self, size_t u0, size_t u1, size_t parts) -> void {
    if (parts == 1 || u1 - u0 < 2) {
      ends.push_back(u1);
      for (size_t p = 1; p < parts; ++p) ends.push_back(u1);  // empty blocks (a tiny skin)
      return;
    }
    double total = 0;
    for (size_t k = u0; k < u1; ++k) total += unit_cost[units[k]];
    size_t best_shared = SIZE_MAX, best_mid = u0 + 1;
    for (size_t c = 0; c < 4; ++c) {
      order.assign(units.begin() + static_cast<std::ptrdiff_t>(u0),
                   units.begin() + static_cast<std::ptrdiff_t>(u1));
      std::sort(order.begin(), order.end(), [&](uint32_t a, uint32_t b) {
        return key[a][c] < key[b][c] || (key[a][c] == key[b][c] && a < b);
      });
      double acc = 0;
      size_t mid = 0;
      while (mid + 1 < order.size() && acc + unit_cost[order[mid]] <= total / 2)
        acc += unit_cost[order[mid++]];
      if (mid == 0) ++mid;
      size_t shared = 0;
      for (size_t k = 0; k < order.size(); ++k) {
        const uint8_t bit = k < mid ? 1 : 2;
        for_unit(order[k], [&](int p) {
          uint8_t& s = side[static_cast<size_t>(p)];
          if (s == 0) marked.push_back(p);
          if ((s | bit) == 3 && s != 3) ++shared;
          s |= bit;
        });
      }
      for (const int p : marked) side[static_cast<size_t>(p)] = 0;
      marked.clear();
      if (shared < best_shared) {
        best_shared = shared;
        best_mid = u0 + mid;
        best_order = order;
      }
    }
    std::copy(best_order.begin(), best_order.end(),
              units.begin() + static_cast<std::ptrdiff_t>(u0));
    self(self, u0, best_mid, parts / 2);
    self(self, best_mid, u1, parts / 2);
  };
  bisect(bisect, 0, nunits, nblocks);
  // Within a block, its units in skin order.
  begin.assign(1, 0);
  for (const size_t end : ends) {
    std::sort(units.begin() + static_cast<std::ptrdiff_t>(begin.back()),
              units.begin() + static_cast<std::ptrdiff_t>(end));
    begin.push_back(end);
  }
}

}  // namespace

void DeformerState::find_patches(const BindTable& t, std::vector<int>& vertex_patch,
                                 std::vector<int>& patch_vertices) {
  const LimitSurfaceImpl& S = surface_impl(*surface);
  const size_t handles = static_cast<size_t>(S.handle_count());

  const size_t n = t.skin_vertex_count();
  vertex_patch.assign(n, -1);
  // Patches are looked up once; PatchInfo is shared by every vertex on the same patch.
  std::vector<int> patch_slot(handles, -1);
  // The patch lookups (a quadtree descent each) in parallel, the slot numbering in skin order.
  std::vector<const Far::PatchTable::PatchHandle*> handle(n, nullptr);
  tbb::parallel_for(tbb::blocked_range<size_t>(0, n, 4096),
                    [&](const tbb::blocked_range<size_t>& r) {
                      for (size_t i = r.begin(); i < r.end(); ++i) {
                        const BoundLocation& l = t.locations()[i];
                        if (l.ptex_face >= 0) handle[i] = &S.find_patch(l.ptex_face, l.u, l.v);
                      }
                    });
  // Sparse deep patches from their roots (LimitSurfaceImpl::rooted): an exact end cap always
  // (its vertices go in stencil groups whatever their number), a regular one holding fewer than
  // kRootedBelow vertices (which would go there too: a deep patch's 16 points cost more per pose
  // than so few vertices' weights). The deep points of the patches rooted are then never
  // factorized.
  if (!S.root_of_patch.empty()) {
    std::vector<int> on(handles / 2, 0);
    for (size_t i = 0; i < n; ++i)
      if (handle[i]) ++on[static_cast<size_t>(handle[i]->patchIndex)];
    for (size_t i = 0; i < n; ++i)
      if (handle[i])
        if (const Far::PatchTable::PatchHandle* r = S.rooted(*handle[i]))
          if (!S.is_regular(*handle[i]) ||
              on[static_cast<size_t>(handle[i]->patchIndex)] < kRootedBelow)
            handle[i] = r;
  }
  patch_vertices.clear();
  // Blocks of skin vertices, a power of two of them, each at least kBlockVertices long on
  // average (a 40k skin: two; the fewer, the fuller the groups); the patches of each block
  // numbered apart. A block is a set of units of kUnitVertices consecutive vertices (1536 bytes
  // of output: every output cache line but those at a unit's ends is written by one thread), the
  // units split between the blocks by bisect_units, so that each block covers a region of
  // the surface and reads patches of its own. Blocks of consecutive vertex ranges shared most
  // patches: skins come ordered by how they were made (an icosphere level by level, a
  // Subdivision Surface's cage vertices, then its edges' and faces' points), and each half of
  // such a skin covers the whole cage. On Blender's UV sphere at 40k both blocks read 5265
  // patches where the skin touches 3830, and a LIMIT frame took 156 us against 132 with the
  // units bisected (POLY_TRANSLATION 172 against 137; the body cage 112 against 105).
  // The splits balance an estimate of the work rather than the vertex count, so that neither
  // thread finishes early and takes the other's groups (whose cache lines the other then wins
  // back in the next pose: on the UV sphere at 40k the block holding more of the poles' sparse
  // patches took 190-225 us against 140-150 us on two threads, and its patch points took 4 times
  // as long to compute as on one thread). A vertex costs its lane plus its share of its patch's
  // fixed cost (the patch's points, its groups' empty lanes, or, a sparse patch near a valence-N
  // vertex being evaluated from stencils, their 2N + 8 terms).
  constexpr size_t kBlockVertices = 16384;
  constexpr double kPatchCost = 4.0;  // lanes' worth of work a patch costs besides its lanes
  size_t nblocks = 1;
  while (n / (2 * nblocks) >= kBlockVertices) nblocks *= 2;
  const size_t nunits = (n + kUnitVertices - 1) / kUnitVertices;
  auto unit_range = [n](size_t u) {
    return std::pair<size_t, size_t>{u * kUnitVertices, std::min(n, (u + 1) * kUnitVertices)};
  };
  // The units (u: vertices kUnitVertices u on) block by block, each block's in skin order.
  std::vector<uint32_t> block_units(nunits);
  std::vector<size_t> block_unit_begin;  // #blocks+1 into block_units
  if (nblocks > 1) {
    const CageTopology& topo = S.topology;
    std::vector<int> valence(static_cast<size_t>(topo.vertex_count), 0);
    for (const int v : topo.face_vertices) ++valence[static_cast<size_t>(v)];
    // Per ptex face, (2N + 8) / 16 for the highest valence N at its face (an n-gon's centre has
    // valence n): 1.5 on a regular face, 8.5 next to a valence-64 pole.
    std::vector<double> ptex_weight(S.ptex_to_face.size());
    for (size_t q = 0; q < ptex_weight.size(); ++q) {
      const int f = S.ptex_to_face[q];
      const int size = topo.face_sizes[static_cast<size_t>(f)];
      int N = size == 4 ? 4 : size;
      const int* fv = &topo.face_vertices[static_cast<size_t>(S.face_offset[f])];
      for (int k = 0; k < size; ++k) N = std::max(N, valence[static_cast<size_t>(fv[k])]);
      ptex_weight[q] = (2.0 * N + 8.0) / 16.0;
    }
    std::vector<int> on_patch(handles, 0);
    for (size_t i = 0; i < n; ++i)
      if (handle[i]) ++on_patch[static_cast<size_t>(handle[i]->patchIndex)];
    auto cost = [&](size_t i) {
      if (!handle[i]) return 0.0;
      return 1.0 + kPatchCost * ptex_weight[static_cast<size_t>(t.locations()[i].ptex_face)] /
                       on_patch[static_cast<size_t>(handle[i]->patchIndex)];
    };
    // Per unit: its work; four keys to order units by: its centre (of its bind-time vertices'
    // box) along x, y and z, and the ptex face its middle vertex is bound to (cages are mostly
    // modelled face by face: a range of faces is often a region); and its distinct patches,
    // listed once, which the cuts count (a few per unit) instead of every vertex again.
    std::vector<double> unit_cost(nunits, 0.0);
    std::vector<std::array<float, 4>> key(nunits);
    std::vector<size_t> unit_patch_begin(nunits + 1, 0);
    std::vector<int> unit_patches;
    const float* rest = t.rest_skin().data();
    for (size_t u = 0; u < nunits; ++u) {
      const auto [i0, i1] = unit_range(u);
      float lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
      const size_t first = unit_patches.size();
      for (size_t i = i0; i < i1; ++i) {
        unit_cost[u] += cost(i);
        if (handle[i]) unit_patches.push_back(handle[i]->patchIndex);
        for (size_t k = 0; k < 3; ++k) {
          lo[k] = std::min(lo[k], rest[3 * i + k]);
          hi[k] = std::max(hi[k], rest[3 * i + k]);
        }
      }
      for (size_t k = 0; k < 3; ++k) key[u][k] = 0.5f * (lo[k] + hi[k]);
      const size_t middle = i0 + (i1 - i0) / 2;
      key[u][3] = static_cast<float>(t.locations()[middle].ptex_face);
      std::sort(unit_patches.begin() + static_cast<std::ptrdiff_t>(first), unit_patches.end());
      unit_patches.erase(std::unique(unit_patches.begin() + static_cast<std::ptrdiff_t>(first),
                                     unit_patches.end()),
                         unit_patches.end());
      unit_patch_begin[u + 1] = unit_patches.size();
    }
    bisect_units(unit_cost, key, unit_patch_begin, unit_patches, handles, nblocks, block_units,
                 block_unit_begin);
  } else {
    for (size_t u = 0; u < nunits; ++u) block_units[u] = static_cast<uint32_t>(u);
    block_unit_begin = {0, nunits};
  }
  block_patch_begin.assign(1, 0);
  block_quad_begin.assign(1, 0);
  std::vector<int> numbered;  // patch indices numbered in the current block
  // The block's cage sub-quad of each ptex face it reads.
  std::vector<int> quad_of(static_cast<size_t>(surface->ptex_face_count()), -1);
  auto close_block = [&] {
    block_patch_begin.push_back(patches.size());
    block_quad_begin.push_back(static_cast<int>(quad_ptex.size()));
    for (const int p : numbered) patch_slot[static_cast<size_t>(p)] = -1;
    for (int q = block_quad_begin[block_quad_begin.size() - 2]; q < block_quad_begin.back(); ++q)
      quad_of[static_cast<size_t>(quad_ptex[static_cast<size_t>(q)])] = -1;
    numbered.clear();
  };
  // A vertex in its block: its patch numbered in the block on its first vertex there.
  auto number_vertex = [&](size_t i) {
    const BoundLocation& l = t.locations()[i];
    if (l.ptex_face < 0) return;
    const Far::PatchTable::PatchHandle& h = *handle[i];
    int& slot = patch_slot[h.patchIndex];
    if (slot < 0) {
      numbered.push_back(h.patchIndex);
      PatchInfo pi;
      pi.handle = h;
      pi.cv_offset = h.vertIndex;
      const Far::PatchParam param = S.patch_param(h);
      pi.regular = S.is_regular(h);
      pi.boundary = static_cast<uint8_t>(param.GetBoundary());
      pi.scale = 1.0f / param.GetParamFraction();
      pi.u0 = float(param.GetU());
      pi.v0 = float(param.GetV());
      pi.ptex = l.ptex_face;
      int& quad = quad_of[static_cast<size_t>(l.ptex_face)];
      if (quad < 0) {
        quad = static_cast<int>(quad_ptex.size());
        quad_ptex.push_back(l.ptex_face);
      }
      pi.quad = quad;
      pi.ncv = S.patch_points(h).count;
      slot = static_cast<int>(patches.size());
      patches.push_back(pi);
      patch_vertices.push_back(0);
    }
    ++patch_vertices[static_cast<size_t>(slot)];
    vertex_patch[i] = slot;
  };
  for (size_t b = 0; b + 1 < block_unit_begin.size(); ++b) {
    for (size_t k = block_unit_begin[b]; k < block_unit_begin[b + 1]; ++k) {
      const auto [i0, i1] = unit_range(block_units[k]);
      for (size_t i = i0; i < i1; ++i) number_vertex(i);
    }
    close_block();
  }
}

ControlStencils DeformerState::number_points() {
  std::vector<int> cv_slot(static_cast<size_t>(surface->control_point_count()), -1);
  // The patches' points, numbered compactly (shared between the patches of a block: each block
  // computes its own, in the task that deforms it), and their stencils.
  block_point_begin.assign(1, 0);
  for (size_t b = 0; b + 1 < block_patch_begin.size(); ++b) {
    const size_t block_first_point = points.size();
    for (size_t p = block_patch_begin[b]; p < block_patch_begin[b + 1]; ++p) {
      PatchInfo& pi = patches[p];
      pi.compact_offset = static_cast<int>(patch_cvs.size());
      const int* cvs = surface_impl(*surface).patch_points(pi.handle).index;
      for (int k = 0; k < pi.ncv; ++k) {
        int& compact = cv_slot[cvs[k]];
        if (compact < 0) {
          compact = static_cast<int>(points.size());
          points.push_back(cvs[k]);
        }
        patch_cvs.push_back(compact);
      }
    }
    for (size_t i = block_first_point; i < points.size(); ++i) cv_slot[points[i]] = -1;
    block_point_begin.push_back(points.size());
  }
  // A skin that reads three quarters of the surface's points or more shares the surface's full
  // table, factorized once per affector (as does any skin once the table exists); others
  // factorize their own points and what those depend on. Measured on the body cage (36773
  // points, Blender's skins, two threads): at 10k skin vertices (25 % of the points) the Deformer
  // build takes 9 ms with its own points against 20 ms for the full table, at 40k (37 %) 19
  // against 25 ms. The first bind of an affector is what a rigger waits for.
  const LimitSurfaceImpl& S = surface_impl(*surface);
  // (Local points count only where the full table factorizes them: LimitSurfaceImpl::all_stencils.)
  const size_t table_points = static_cast<size_t>(S.refined_vertices) +
                              (S.bilinear_end_caps ? 0 : static_cast<size_t>(S.local_points));
  if (S.has_all_stencils() || 4 * points.size() >= 3 * table_points)
    shared_stencils = &S.all_stencils();
  if (shared_stencils) return {};
  ControlStencils closure = S.factorize_closure(points);
  own_stencils = closure.compact(points);
  return closure;
}

std::vector<char> DeformerState::place_patches(const std::vector<char>& in_stencils) {
  // Points computed every pose: those of the patches evaluated from them.
  std::vector<char> per_pose(points.size(), 0);
  block_regular_begin.clear();
  for (size_t b = 0; b + 1 < block_patch_begin.size(); ++b) {
    block_regular_begin.push_back(regular_count);
    for (size_t p = block_patch_begin[b]; p < block_patch_begin[b + 1]; ++p) {
      PatchInfo& pi = patches[p];
      pi.pose_points = !in_stencils[p];
      const int* cvs = &patch_cvs[static_cast<size_t>(pi.compact_offset)];
      if (pi.pose_points)
        for (int k = 0; k < pi.ncv; ++k) per_pose[static_cast<size_t>(cvs[k])] = 1;
      regular_slot.push_back(pi.pose_points && pi.regular ? regular_count++ : -1);
      if (regular_slot.back() >= 0) slot_points.insert(slot_points.end(), cvs, cvs + 16);
      kernel_patches.push_back({pi.u0, pi.v0, pi.scale, pi.boundary, regular_slot.back(), pi.quad});
    }
  }
  block_regular_begin.push_back(regular_count);
  return per_pose;
}

void DeformerState::build_pose_stencils(const std::vector<char>& per_pose,
                                        const ControlStencils& closure) {
  const LimitSurfaceImpl& S = surface_impl(*surface);
  const ControlStencils& flat = shared_stencils ? *shared_stencils : closure;  // by control point
  // A point's stencil is replaced by its mask where it is longer than this and than the mask.
  // Around valence 3 to 8 stencils stay shorter (2N + 8 weights at most on the cage's level), so
  // only high-valence vertices (poles, n-gon centres) are refined per pose.
  constexpr int kLongStencil = 32;
  auto refined = [&](int p, const ControlStencils::Stencil& s) {
    return s.size > kLongStencil && S.mask_size(p) < s.size;
  };
  PoseRefinement& R = refinement;
  std::vector<int> step_of(static_cast<size_t>(S.refined_vertices + S.local_points), -1);
  std::vector<int> wave;  // per step
  const int V = S.cage_vertices;
  // The step computing control point p (made with those it reads first, so steps are in
  // dependency order); the recursion is as deep as the isolation (a level reads the one above).
  std::function<int(int)> step_for = [&](int p) -> int {
    int& known = step_of[static_cast<size_t>(p)];
    if (known >= 0) return known;
    const ControlStencils::Stencil s = flat[p];
    std::vector<std::pair<int, double>> entries;
    int w = 0;
    if (refined(p, s)) {
      std::vector<std::pair<int, double>> mask;
      S.visit_mask(p, [&](int q, double weight) { mask.emplace_back(q, weight); });
      for (const auto& [q, weight] : mask) {
        if (q < V) {
          entries.emplace_back(q, weight);
          continue;
        }
        const int sq = step_for(q);
        entries.emplace_back(V + sq, weight);
        w = std::max(w, wave[static_cast<size_t>(sq)] + 1);
      }
    } else {
      for (int e = 0; e < s.size; ++e) entries.emplace_back(s.vertex[e], s.weight[e]);
    }
    for (const auto& [q, weight] : entries) {
      R.source.push_back(q);
      R.weight.push_back(weight);
    }
    R.begin.push_back(static_cast<int>(R.source.size()));
    wave.push_back(w);
    const int step = static_cast<int>(wave.size()) - 1;
    step_of[static_cast<size_t>(p)] = step;
    return step;
  };

  stencil_begin.push_back(0);
  // Compact points are numbered block by block (number_points): so are the pose points and the
  // refined ones.
  block_pose_begin.clear();
  block_result_begin.clear();
  for (size_t b = 0; b + 1 < block_point_begin.size(); ++b) {
    block_pose_begin.push_back(static_cast<int>(pose_cvs.size()));
    block_result_begin.push_back(static_cast<int>(R.result.size()));
    for (size_t i = block_point_begin[b]; i < block_point_begin[b + 1]; ++i) {
      if (!per_pose[i]) continue;
      pose_cvs.push_back(static_cast<int>(i));
      const ControlStencils::Stencil s = point_stencil(static_cast<int>(i));
      if (refined(points[i], s)) {
        R.result.emplace_back(static_cast<int>(i), step_for(points[i]));
      } else {
        stencil_vertex.insert(stencil_vertex.end(), s.vertex, s.vertex + s.size);
        stencil_weight.insert(stencil_weight.end(), s.weight, s.weight + s.size);
      }
      stencil_begin.push_back(static_cast<int>(stencil_vertex.size()));
    }
  }
  block_pose_begin.push_back(static_cast<int>(pose_cvs.size()));
  block_result_begin.push_back(static_cast<int>(R.result.size()));
  if (R.result.empty()) return;

  // Steps renumbered wave by wave (stable: dependency order within a wave).
  const size_t nsteps = R.steps();
  const int nwaves = *std::max_element(wave.begin(), wave.end()) + 1;
  std::vector<int> order(nsteps), renamed(nsteps);
  for (size_t k = 0; k < nsteps; ++k) order[k] = static_cast<int>(k);
  std::stable_sort(order.begin(), order.end(), [&](int a, int b) {
    return wave[static_cast<size_t>(a)] < wave[static_cast<size_t>(b)];
  });
  for (size_t k = 0; k < nsteps; ++k) renamed[static_cast<size_t>(order[k])] = static_cast<int>(k);
  PoseRefinement sorted;
  for (const int old : order) {
    for (int e = R.begin[static_cast<size_t>(old)]; e < R.begin[static_cast<size_t>(old) + 1];
         ++e) {
      const int q = R.source[static_cast<size_t>(e)];
      sorted.source.push_back(q < V ? q : V + renamed[static_cast<size_t>(q - V)]);
      sorted.weight.push_back(R.weight[static_cast<size_t>(e)]);
    }
    sorted.begin.push_back(static_cast<int>(sorted.source.size()));
  }
  for (int w = 0; w < nwaves; ++w)
    sorted.wave_end.push_back(static_cast<int>(
        std::upper_bound(order.begin(), order.end(), w,
                         [&](int value, int step) { return value < wave[size_t(step)]; }) -
        order.begin()));
  for (const auto& [point, step] : R.result)
    sorted.result.emplace_back(point, renamed[static_cast<size_t>(step)]);
  R = std::move(sorted);
}

}  // namespace ptf
