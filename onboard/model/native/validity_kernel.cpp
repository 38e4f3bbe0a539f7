// Validity kernel for the configuration-switch planner: one call per configuration answers "is every
// collision pair at least its margin apart and every walled frame inside its walls?" (issue 14 item 3).
//
// The same model as onboard/model/robot_model.py, handed over as flat arrays by
// onboard/model/collision_check.py (no Pinocchio types cross the boundary):
//   forward kinematics   oMi[j] = oMi[parent(j)] * placement(j) * X_j(q)   (revolute / prismatic, unit axis)
//   geometry placements  oMg = oMi[joint(g)] * placement(g)
//   sphere bounds        per pair, |c_a - c_b| - r_a - r_b of one sphere around each object (ground:
//                        n.c - d - r), then, if that is not above the margin, the minimum of the same over
//                        the pieces' spheres (robot_model.py, _build_bounds): lower bounds of the pair's
//                        distance, so a pair whose bound is above its margin cannot be closer and is skipped
//   capsule bound        when set (vk_set_capsules), instead of the pieces' spheres: the distance between
//                        capsules that contain the two objects (segment-segment distance, Ericson 2005,
//                        sec. 5.1.9, minus the radii); exact when both objects are capsules or spheres, so
//                        such pairs are decided without coal
//   exact test           coal::ComputeCollision with security_margin = the pair's margin (early-exit GJK)
//   walls (paper eq. 2-4) p = R_b^T (p_f - p_b); excess = max(max(p - hi), max(lo - p), |p| - R) <= -limit
// The answer: -1 valid, k in [0, n_pairs) the first pair closer than its margin, n_pairs + w wall w.
// Plain C ABI, loaded with ctypes: no binding library, no Python objects.

#include <algorithm>
#include <cmath>
#include <memory>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <coal/collision.h>
#include <coal/distance.h>
#include <coal/shape/geometric_shapes.h>

namespace {

struct Pose {
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  Eigen::Vector3d t = Eigen::Vector3d::Zero();
  Pose operator*(const Pose& o) const { return Pose{R * o.R, R * o.t + t}; }
};

Pose pose_from(const double* m) {  // row-major 4 x 4 homogeneous matrix
  Pose p;
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) p.R(r, c) = m[4 * r + c];
    p.t(r) = m[4 * r + 3];
  }
  return p;
}

Eigen::Vector3d vec3(const double* p) { return Eigen::Vector3d(p[0], p[1], p[2]); }

// squared distance between segments p1-q1 and p2-q2 (Ericson, Real-Time Collision Detection, 5.1.9)
double segment_distance2(const Eigen::Vector3d& p1, const Eigen::Vector3d& q1, const Eigen::Vector3d& p2,
                         const Eigen::Vector3d& q2) {
  const Eigen::Vector3d d1 = q1 - p1, d2 = q2 - p2, r = p1 - p2;
  const double a = d1.squaredNorm(), e = d2.squaredNorm(), f = d2.dot(r);
  const double eps = 1e-18;
  double s, t;
  if (a <= eps && e <= eps) return r.squaredNorm();
  if (a <= eps) {
    s = 0.0;
    t = std::clamp(f / e, 0.0, 1.0);
  } else {
    const double c = d1.dot(r);
    if (e <= eps) {
      t = 0.0;
      s = std::clamp(-c / a, 0.0, 1.0);
    } else {
      const double b = d1.dot(d2), denom = a * e - b * b;
      s = denom > eps ? std::clamp((b * f - c * e) / denom, 0.0, 1.0) : 0.0;
      t = (b * s + f) / e;
      if (t < 0.0) {
        t = 0.0;
        s = std::clamp(-c / a, 0.0, 1.0);
      } else if (t > 1.0) {
        t = 1.0;
        s = std::clamp((b - c) / a, 0.0, 1.0);
      }
    }
  }
  return ((p1 + s * d1) - (p2 + t * d2)).squaredNorm();
}

enum JointType { REVOLUTE = 0, PRISMATIC = 1 };
enum Shape { BOX = 0, CYLINDER = 1, CAPSULE = 2, SPHERE = 3, HALFSPACE = 4, CONVEX = 5 };

struct Kernel {
  int nq = 0;
  std::vector<int> jparent, jtype, jq;
  std::vector<Eigen::Vector3d> jaxis;
  std::vector<Pose> jplace, oMi;
  std::vector<int> gjoint;
  std::vector<Pose> gplace;
  std::vector<std::shared_ptr<coal::CollisionGeometry>> shapes;
  std::vector<int> shapes_kind;
  std::vector<int> sjoint;
  std::vector<Eigen::Vector3d> slocal, sworld, cworld;
  std::vector<double> srad;
  std::vector<Eigen::Vector3d> clocal;  // one sphere around each object (centre in its joint frame)
  std::vector<double> crad;
  bool capsules = false;  // containing capsules set: they replace the pieces' spheres as the second bound
  std::vector<Eigen::Vector3d> k0local, k1local, k0world, k1world;
  std::vector<double> krad;
  std::vector<char> kexact;
  std::vector<int> pa, pb, psp_start, psp_a, psp_b;
  std::vector<double> pmargin;
  std::vector<bool> pground;
  std::vector<coal::ComputeCollision> calc;
  std::vector<coal::CollisionRequest> req;
  std::vector<int> wjoint, wbjoint;
  std::vector<Pose> wplace, wbplace;
  std::vector<Eigen::Vector3d> wlo, whi;
  std::vector<double> wrad;
  double wall_limit = 0.0;
  std::vector<int> free_idx;
  std::vector<double> q;
  long long exact_queries = 0;
  // measure (vk_measure): exact distances with witness points, per pair, and d(distance)/dq
  std::vector<coal::ComputeDistance> dcalc;
  std::vector<int> pgroups;                 // bit i: the pair belongs to group i (vk_set_groups)
  int ngroups = 0;
  std::vector<double> lb, ed;               // per call: lower bound, exact distance (NaN: not computed)
  std::vector<Eigen::Vector3d> e1, e2;      // per call: witness points on pa[k], pb[k] (world)
  std::vector<Eigen::Vector3d> jw_axis;     // per call: joint axes and origins in the world
  // temporal coherence (vk_set_coherence): a pair's last exact distance d_at, at q_at, bounds it at any q from
  // below by d_at - sum_j w_j |q_j - q_at_j| (w_j: how far joint j can move a point of either object relative
  // to the other per unit of q_j, over the joints on one object's side of their common ancestor only)
  bool coherent = false;
  std::vector<std::vector<std::pair<int, double>>> pweight;
  std::vector<char> pbounded;               // per pair: its weights are finite (no unbounded prismatic joint)
  std::vector<double> d_at, q_at;           // per pair: last exact distance (NaN: none), where (np x nq)
  const double* cur_q = nullptr;            // the configuration measure() is evaluating

  void forward(const double* qv) {
    oMi[0] = Pose{};
    for (size_t j = 1; j < jparent.size(); ++j) {
      Pose x;
      const double v = jq[j] >= 0 ? qv[jq[j]] : 0.0;
      if (jtype[j] == REVOLUTE)
        x.R = Eigen::AngleAxisd(v, jaxis[j]).toRotationMatrix();
      else
        x.t = v * jaxis[j];
      oMi[j] = oMi[jparent[j]] * jplace[j] * x;
    }
  }

  // lower bound of the distance between box ``box`` and the capsule containing ``other``: the largest, over
  // the box's six faces, of the capsule segment's lowest height above the face's plane, minus its radius;
  // -inf when ``box`` is not a box
  double box_bound(int box, int other) const {
    if (shapes_kind[box] != BOX) return -INFINITY;
    const Pose B = oMi[gjoint[box]] * gplace[box];
    const Eigen::Vector3d a = B.R.transpose() * (k0world[other] - B.t);
    const Eigen::Vector3d c = B.R.transpose() * (k1world[other] - B.t);
    const auto* bx = static_cast<const coal::Box*>(shapes[box].get());
    double best = -INFINITY;
    for (int i = 0; i < 3; ++i) {
      const double h = bx->halfSide[i];
      best = std::max(best, std::min(a[i], c[i]) - h);     // + face
      best = std::max(best, std::min(-a[i], -c[i]) - h);   // - face
    }
    return best - krad[other];
  }

  // lower bounds of pair k's distance at the last forward() + place_bounds(): the containing capsules' distance
  // (ground: the capsule's lowest point), exact when both objects are capsules or spheres
  double capsule_bound(size_t k) const {
    const int a = pa[k], b = pb[k];
    if (pground[k]) {
      const int plane = psp_b[psp_start[k]], other = plane == a ? b : a;
      const auto* hs = static_cast<const coal::Halfspace*>(shapes[plane].get());
      return std::min(hs->n.dot(k0world[other]), hs->n.dot(k1world[other])) - hs->d - krad[other];
    }
    return std::sqrt(segment_distance2(k0world[a], k1world[a], k0world[b], k1world[b])) - krad[a] - krad[b];
  }

  // ... and the pieces' spheres (ground pairs: psp_b holds the plane; bound = n . c - d - r)
  double sphere_bound(size_t k) const {
    double bound = INFINITY;
    for (int i = psp_start[k]; i < psp_start[k + 1]; ++i) {
      double d;
      if (pground[k]) {
        const auto* hs = static_cast<const coal::Halfspace*>(shapes[psp_b[i]].get());
        d = hs->n.dot(sworld[psp_a[i]]) - hs->d - srad[psp_a[i]];
      } else {
        d = (sworld[psp_a[i]] - sworld[psp_b[i]]).norm() - srad[psp_a[i]] - srad[psp_b[i]];
      }
      bound = std::min(bound, d);
    }
    return bound;
  }

  // the best of them for the measure (with capsules: plus a box's face planes)
  double lower_bound(size_t k) const {
    if (!capsules) return sphere_bound(k);
    const double d = capsule_bound(k);
    return pground[k] ? d : std::max(d, std::max(box_bound(pa[k], pb[k]), box_bound(pb[k], pa[k])));
  }

  void place_bounds() {
    if (!capsules)
      for (size_t s = 0; s < sjoint.size(); ++s) sworld[s] = oMi[sjoint[s]].R * slocal[s] + oMi[sjoint[s]].t;
    if (capsules)
      for (size_t g = 0; g < gjoint.size(); ++g) {
        const Pose& J = oMi[gjoint[g]];
        k0world[g] = J.R * k0local[g] + J.t;
        k1world[g] = J.R * k1local[g] + J.t;
      }
  }

  double exact(size_t k) {
    if (!std::isnan(ed[k])) return ed[k];
    const int a = pa[k], b = pb[k];
    const Pose A = oMi[gjoint[a]] * gplace[a], B = oMi[gjoint[b]] * gplace[b];
    coal::DistanceRequest req_d(true);
    coal::DistanceResult res;
    ++exact_queries;
    dcalc[k](coal::Transform3s(A.R, A.t), coal::Transform3s(B.R, B.t), req_d, res);
    ed[k] = res.min_distance;
    e1[k] = res.nearest_points[0];
    e2[k] = res.nearest_points[1];
    if (coherent && cur_q != nullptr) {
      d_at[k] = ed[k];
      std::copy(cur_q, cur_q + nq, q_at.begin() + static_cast<std::ptrdiff_t>(k) * nq);
    }
    return ed[k];
  }

  // the coherence bound of pair k at q (-inf without a last exact distance); GJK's tolerance kept aside
  double coherence_bound(size_t k, const double* qv) const {
    if (!coherent || !pbounded[k] || std::isnan(d_at[k]) || d_at[k] < 0.0) return -INFINITY;
    const double* qa = q_at.data() + k * static_cast<size_t>(nq);
    double m = 0.0;
    for (const auto& [i, w] : pweight[k]) m += w * std::fabs(qv[i] - qa[i]);
    return d_at[k] - m - 1e-5;
  }

  // how far from joint j's origin a point of object g can be, over every configuration: the placements down
  // its chain, the travel of each prismatic joint on the way (qmax: |q| bound per q index), its sphere
  double reach(int j, int g, const double* qmax) const {
    double r = clocal[g].norm() + crad[g];
    for (int i = gjoint[g]; i != j && i > 0; i = jparent[i]) {
      r += jplace[i].t.norm();
      if (jtype[i] == PRISMATIC && jq[i] >= 0) r += qmax[jq[i]];
    }
    return r;
  }

  void set_coherence(bool on, const double* qmax) {
    coherent = false;
    const size_t np = pa.size();
    pweight.assign(np, {});
    pbounded.assign(np, 0);
    d_at.assign(np, NAN);
    q_at.assign(np * static_cast<size_t>(nq), 0.0);
    if (!on) return;
    for (size_t k = 0; k < np; ++k) {
      std::vector<int> anc_a, anc_b;
      for (int i = gjoint[pa[k]]; i > 0; i = jparent[i]) anc_a.push_back(i);
      for (int i = gjoint[pb[k]]; i > 0; i = jparent[i]) anc_b.push_back(i);
      auto side = [&](const std::vector<int>& mine, const std::vector<int>& other, int g) {
        for (int j : mine) {
          if (std::find(other.begin(), other.end(), j) != other.end() || jq[j] < 0) continue;
          const double w = jtype[j] == PRISMATIC ? 1.0 : reach(j, g, qmax);
          if (!std::isfinite(w)) return false;
          pweight[k].emplace_back(jq[j], w);
        }
        return true;
      };
      pbounded[k] = side(anc_a, anc_b, pa[k]) && side(anc_b, anc_a, pb[k]);   // else never bounded this way
    }
    coherent = true;
  }

  // n^T J_p over all q (added into g): the linear velocity of point p rigidly attached to joint j's body
  void add_point_gradient(int j, const Eigen::Vector3d& p, const Eigen::Vector3d& n, double sign, double* g) const {
    for (; j > 0; j = jparent[j]) {
      if (jq[j] < 0) continue;
      const Eigen::Vector3d& a = jw_axis[j];
      const double v = jtype[j] == REVOLUTE ? a.dot((p - oMi[j].t).cross(n)) : a.dot(n);
      g[jq[j]] += sign * v;
    }
  }

  // Every pair closer than ``horizon`` (exact distance, witness points, gradient) and, per group, its closest
  // pair (branch and bound on the lower bounds: the same pair as evaluating all of them, ties to the lower
  // index). Returns the number of entries written (at most max_out), or -1 for a non-finite q.
  int measure(const double* qv, double horizon, double slack, int max_out, int* out_k, double* out_d,
              double* out_p, double* out_g, int* out_has_g, int* out_closest) {
    for (int i = 0; i < nq; ++i)
      if (!std::isfinite(qv[i])) return -1;
    forward(qv);
    place_bounds();
    const size_t np = pa.size();
    lb.resize(np);
    ed.assign(np, NAN);
    e1.resize(np);
    e2.resize(np);
    cur_q = qv;
    for (size_t k = 0; k < np; ++k) lb[k] = std::max(lower_bound(k), coherence_bound(k, qv));
    std::vector<char> listed(np, 0);
    std::vector<int> order;
    order.reserve(np);
    for (size_t k = 0; k < np; ++k)
      if (lb[k] < horizon + slack && exact(k) < horizon) {
        listed[k] = 1;
        order.push_back(static_cast<int>(k));
      }
    for (int grp = 0; grp < ngroups; ++grp) {
      int best = -1;
      double best_d = INFINITY;
      std::vector<int> cand;
      for (size_t k = 0; k < np; ++k)
        if (pgroups[k] >> grp & 1) cand.push_back(static_cast<int>(k));
      std::sort(cand.begin(), cand.end(), [&](int x, int y) { return lb[x] < lb[y] || (lb[x] == lb[y] && x < y); });
      for (int k : cand) {
        if (best >= 0 && lb[k] > best_d + slack) break;
        const double d = exact(k);
        if (d < best_d || (d == best_d && k < best)) {
          best_d = d;
          best = k;
        }
      }
      out_closest[grp] = best;
      if (best >= 0 && !listed[best]) {
        listed[best] = 1;
        order.push_back(best);
      }
    }
    jw_axis.resize(jparent.size());
    for (size_t j = 1; j < jparent.size(); ++j) jw_axis[j] = oMi[j].R * jaxis[j];
    int n = 0;
    for (int k : order) {
      if (n >= max_out) break;
      out_k[n] = k;
      out_d[n] = ed[k];
      for (int i = 0; i < 3; ++i) {
        out_p[6 * n + i] = e1[k](i);
        out_p[6 * n + 3 + i] = e2[k](i);
      }
      double* g = out_g + static_cast<size_t>(n) * nq;
      std::fill(g, g + nq, 0.0);
      out_has_g[n] = 0;
      const int a = pa[k], b = pb[k];
      Eigen::Vector3d nrm;
      bool ok = true;
      if (pground[k]) {
        nrm = Eigen::Vector3d::UnitZ();
      } else {
        const Eigen::Vector3d diff = e1[k] - e2[k];
        const double len = diff.norm();
        if (len < 1e-9) ok = false;
        else nrm = (ed[k] >= 0 ? 1.0 : -1.0) * diff / len;
      }
      if (ok) {
        // d(distance)/dq = n^T (J_1 - J_2), n from the second body's witness point to the first's (ground: +z,
        // the plane being static); the order of the two bodies does not change it
        if (pground[k]) {
          const int plane = psp_b[psp_start[k]], other = plane == a ? b : a;
          add_point_gradient(gjoint[other], other == a ? e1[k] : e2[k], nrm, 1.0, g);
        } else {
          add_point_gradient(gjoint[a], e1[k], nrm, 1.0, g);
          add_point_gradient(gjoint[b], e2[k], nrm, -1.0, g);
        }
        out_has_g[n] = 1;
      }
      ++n;
    }
    return n;
  }

  int check(const double* qv) {
    for (int i = 0; i < nq; ++i)
      if (!std::isfinite(qv[i])) return 0;
    forward(qv);
    for (size_t w = 0; w < wjoint.size(); ++w) {
      const Pose f = oMi[wjoint[w]] * wplace[w];
      const Pose b = oMi[wbjoint[w]] * wbplace[w];
      const Eigen::Vector3d p = b.R.transpose() * (f.t - b.t);
      const double excess = std::max(std::max((p - whi[w]).maxCoeff(), (wlo[w] - p).maxCoeff()), p.norm() - wrad[w]);
      if (!(excess <= -wall_limit)) return static_cast<int>(pa.size() + w);
    }
    place_bounds();
    for (size_t g = 0; g < gjoint.size(); ++g) cworld[g] = oMi[gjoint[g]].R * clocal[g] + oMi[gjoint[g]].t;
    for (size_t k = 0; k < pa.size(); ++k) {
      const int a = pa[k], b = pb[k];
      if (pground[k]) {
        const int plane = psp_b[psp_start[k]], other = plane == a ? b : a;
        const auto* hs = static_cast<const coal::Halfspace*>(shapes[plane].get());
        if (hs->n.dot(cworld[other]) - hs->d - crad[other] > pmargin[k]) continue;
      } else {
        const double reach = pmargin[k] + crad[a] + crad[b];
        if (reach < 0.0 || (cworld[a] - cworld[b]).squaredNorm() > reach * reach) continue;
      }
      if (capsules) {
        if (capsule_bound(k) > pmargin[k]) continue;
        const bool exact = pground[k] ? kexact[psp_b[psp_start[k]] == a ? b : a] : kexact[a] && kexact[b];
        if (exact) return static_cast<int>(k);  // capsules / spheres: that is their distance
        // a box: the other object's capsule against each face's supporting plane (a lower bound too; tight
        // where a capsule, e.g. an upper arm, sits above a flat box, e.g. the chassis)
        if (!pground[k] && (box_bound(a, b) > pmargin[k] || box_bound(b, a) > pmargin[k])) continue;
      } else if (sphere_bound(k) > pmargin[k]) {
        continue;
      }
      const Pose A = oMi[gjoint[a]] * gplace[a], B = oMi[gjoint[b]] * gplace[b];
      coal::CollisionResult res;
      ++exact_queries;
      calc[k](coal::Transform3s(A.R, A.t), coal::Transform3s(B.R, B.t), req[k], res);
      if (res.isCollision()) return static_cast<int>(k);
    }
    return -1;
  }
};

}  // namespace

extern "C" {

void* vk_new(int nj, const int* jparent, const int* jtype, const double* jaxis, const double* jplace, const int* jq,
             int ng, const int* gjoint, const double* gplace, const int* gshape, const double* gparam,
             int ns, const int* sjoint, const double* slocal, const double* srad,
             int np, const int* pa, const int* pb, const int* psp_start, const int* psp_a, const int* psp_b,
             int nw, const int* wjoint, const double* wplace, const int* wbjoint, const double* wbplace,
             const double* wlo, const double* whi, const double* wrad, int nq, const double* clocal,
             const double* crad) {
  auto* k = new Kernel();
  k->nq = nq;
  for (int j = 0; j < nj; ++j) {
    k->jparent.push_back(jparent[j]);
    k->jtype.push_back(jtype[j]);
    k->jaxis.push_back(vec3(jaxis + 3 * j));
    k->jplace.push_back(pose_from(jplace + 16 * j));
    k->jq.push_back(jq[j]);
  }
  k->oMi.resize(nj);
  for (int g = 0; g < ng; ++g) {
    k->gjoint.push_back(gjoint[g]);
    k->gplace.push_back(pose_from(gplace + 16 * g));
    const double* a = gparam + 4 * g;
    std::shared_ptr<coal::CollisionGeometry> s;
    switch (gshape[g]) {
      case BOX: s = std::make_shared<coal::Box>(2 * a[0], 2 * a[1], 2 * a[2]); break;
      case CYLINDER: s = std::make_shared<coal::Cylinder>(a[0], 2 * a[1]); break;
      case CAPSULE: s = std::make_shared<coal::Capsule>(a[0], 2 * a[1]); break;
      case SPHERE: s = std::make_shared<coal::Sphere>(a[0]); break;
      case CONVEX: s = std::make_shared<coal::Sphere>(1.0); break;  // a placeholder until vk_set_convex
      default: s = std::make_shared<coal::Halfspace>(coal::Vec3s(a[0], a[1], a[2]), a[3]); break;
    }
    s->computeLocalAABB();
    k->shapes.push_back(s);
    k->shapes_kind.push_back(gshape[g]);
    k->clocal.push_back(vec3(clocal + 3 * g));
    k->crad.push_back(crad[g]);
  }
  k->cworld.resize(ng);
  for (int s = 0; s < ns; ++s) {
    k->sjoint.push_back(sjoint[s]);
    k->slocal.push_back(vec3(slocal + 3 * s));
    k->srad.push_back(srad[s]);
  }
  k->sworld.resize(ns);
  for (int p = 0; p < np; ++p) {
    k->pa.push_back(pa[p]);
    k->pb.push_back(pb[p]);
    const bool ground = gshape[pa[p]] == HALFSPACE || gshape[pb[p]] == HALFSPACE;
    k->pground.push_back(ground);
    k->calc.emplace_back(k->shapes[pa[p]].get(), k->shapes[pb[p]].get());
    k->dcalc.emplace_back(k->shapes[pa[p]].get(), k->shapes[pb[p]].get());
    coal::CollisionRequest r(coal::NO_REQUEST, 1);
    k->req.push_back(r);
    k->pmargin.push_back(0.0);
  }
  for (int p = 0; p <= np; ++p) k->psp_start.push_back(psp_start[p]);
  for (int i = 0; i < psp_start[np]; ++i) {
    k->psp_a.push_back(psp_a[i]);
    k->psp_b.push_back(psp_b[i]);
  }
  for (int w = 0; w < nw; ++w) {
    k->wjoint.push_back(wjoint[w]);
    k->wplace.push_back(pose_from(wplace + 16 * w));
    k->wbjoint.push_back(wbjoint[w]);
    k->wbplace.push_back(pose_from(wbplace + 16 * w));
    k->wlo.push_back(vec3(wlo + 3 * w));
    k->whi.push_back(vec3(whi + 3 * w));
    k->wrad.push_back(wrad[w]);
  }
  k->q.assign(nq, 0.0);
  return k;
}

// margins per pair (m) and the wall limit: a walled frame must be at least wall_limit inside (< 0: outside by
// at most -wall_limit)
void vk_set_margins(void* h, const double* pmargin, double wall_limit) {
  auto* k = static_cast<Kernel*>(h);
  for (size_t p = 0; p < k->pa.size(); ++p) {
    k->pmargin[p] = pmargin[p];
    k->req[p].security_margin = pmargin[p];
  }
  k->wall_limit = wall_limit;
}

// the configuration the free joints are written into by vk_check_free
void vk_set_template(void* h, const double* q, int nfree, const int* free_idx) {
  auto* k = static_cast<Kernel*>(h);
  k->q.assign(q, q + k->nq);
  k->free_idx.assign(free_idx, free_idx + nfree);
}

int vk_check(void* h, const double* q) { return static_cast<Kernel*>(h)->check(q); }

int vk_check_free(void* h, const double* x) {
  auto* k = static_cast<Kernel*>(h);
  for (size_t i = 0; i < k->free_idx.size(); ++i) k->q[k->free_idx[i]] = x[i];
  return k->check(k->q.data());
}

// straight motion between two free-joint vectors a -> b, states every <= step (L2) apart, end points not
// checked (assumed valid), coarse to fine (odd multiples of the largest power of two below the number of
// parts first, then of each smaller one: an invalid edge is usually found early);
// returns -1 if every state is valid, else the blocking code of the first invalid state found (vk_check)
int vk_check_motion_free(void* h, const double* a, const double* b, double step) {
  auto* k = static_cast<Kernel*>(h);
  const size_t n = k->free_idx.size();
  double len2 = 0.0;
  for (size_t i = 0; i < n; ++i) len2 += (b[i] - a[i]) * (b[i] - a[i]);
  const long parts = std::max(1L, static_cast<long>(std::ceil(std::sqrt(len2) / step - 1e-12)));
  // bisection order over j = 1 .. parts - 1: levels of a binary subdivision
  long stride = 1;
  while (stride < parts) stride <<= 1;
  for (; stride >= 1; stride >>= 1) {
    for (long j = stride; j < parts; j += 2 * stride) {
      const double s = static_cast<double>(j) / static_cast<double>(parts);
      for (size_t i = 0; i < n; ++i) k->q[k->free_idx[i]] = a[i] + s * (b[i] - a[i]);
      const int code = k->check(k->q.data());
      if (code >= 0) return code;
    }
  }
  return -1;
}

// per geometry object: the segment (end points in its joint's frame) and radius of a capsule containing it,
// and whether the object is that capsule (capsules, spheres)
void vk_set_capsules(void* h, const double* p0, const double* p1, const double* r, const int* exact) {
  auto* k = static_cast<Kernel*>(h);
  const size_t ng = k->gjoint.size();
  k->k0local.resize(ng);
  k->k1local.resize(ng);
  k->k0world.resize(ng);
  k->k1world.resize(ng);
  k->krad.resize(ng);
  k->kexact.resize(ng);
  for (size_t g = 0; g < ng; ++g) {
    k->k0local[g] = vec3(p0 + 3 * g);
    k->k1local[g] = vec3(p1 + 3 * g);
    k->krad[g] = r[g];
    k->kexact[g] = static_cast<char>(exact[g] != 0);
  }
  k->capsules = true;
}

// geometry object ``g`` (created as CONVEX) becomes the convex hull of ``n`` points (its joint-frame-free,
// object-frame vertices: a mesh's convex cover, onboard/model/meshes.py); the pairs with it are rebuilt
int vk_set_convex(void* h, int g, int n, const double* pts) {
  auto* k = static_cast<Kernel*>(h);
  if (g < 0 || static_cast<size_t>(g) >= k->shapes.size() || k->shapes_kind[g] != CONVEX || n < 4) return -1;
  auto v = std::make_shared<std::vector<coal::Vec3s>>();
  for (int i = 0; i < n; ++i) v->emplace_back(pts[3 * i], pts[3 * i + 1], pts[3 * i + 2]);
  std::shared_ptr<coal::CollisionGeometry> s(coal::ConvexBase::convexHull(v, static_cast<unsigned>(n), false,
                                                                          "Qt"));
  if (!s) return -1;
  s->computeLocalAABB();
  k->shapes[g] = s;
  for (size_t p = 0; p < k->pa.size(); ++p) {
    if (k->pa[p] != g && k->pb[p] != g) continue;
    k->calc[p] = coal::ComputeCollision(k->shapes[k->pa[p]].get(), k->shapes[k->pb[p]].get());
    k->dcalc[p] = coal::ComputeDistance(k->shapes[k->pa[p]].get(), k->shapes[k->pb[p]].get());
  }
  return 0;
}

// per pair: a bitmask of the groups it belongs to (vk_measure returns each group's closest pair)
void vk_set_groups(void* h, int ngroups, const int* groups) {
  auto* k = static_cast<Kernel*>(h);
  k->ngroups = ngroups;
  k->pgroups.assign(groups, groups + k->pa.size());
}

int vk_measure(void* h, const double* q, double horizon, double slack, int max_out, int* out_k, double* out_d,
               double* out_p, double* out_g, int* out_has_g, int* out_closest) {
  return static_cast<Kernel*>(h)->measure(q, horizon, slack, max_out, out_k, out_d, out_p, out_g, out_has_g,
                                          out_closest);
}

// temporal coherence on (qmax: per q index, the largest |q| a prismatic joint reaches) or off
void vk_set_coherence(void* h, int on, const double* qmax) { static_cast<Kernel*>(h)->set_coherence(on != 0, qmax); }

long long vk_exact_queries(void* h) { return static_cast<Kernel*>(h)->exact_queries; }

void vk_free(void* h) { delete static_cast<Kernel*>(h); }
}
