#include "vdbloc/fusion/time_sync.hpp"

#include <algorithm>
#include <cmath>

#include "vdbloc/core/errors.hpp"
#include "vdbloc/core/transform.hpp"

namespace vdbloc {
namespace {
void checkStamps(const std::vector<double>& t, const char* name) {
  for (std::size_t i = 0; i < t.size(); ++i) {
    if (!std::isfinite(t[i])) throw InvalidInput(std::string("pairNearest: non-finite stamp in stream ") + name);
    if (i && t[i] < t[i - 1]) throw InvalidInput(std::string("pairNearest: stamps of stream ") + name + " are not sorted");
  }
}
}  // namespace

std::vector<SyncPair> pairNearest(const std::vector<double>& a, const std::vector<double>& b, const SyncSettings& s,
                                  SyncStats* stats) {
  if (!(s.tolerance_s >= 0) || !std::isfinite(s.tolerance_s)) throw InvalidInput("pairNearest: tolerance must be finite and >= 0");
  checkStamps(a, "a");
  checkStamps(b, "b");
  std::vector<SyncPair> cand;
  for (std::size_t i = 0; i < a.size(); ++i) {
    // all b within the tolerance are candidates (one_to_one may need the second nearest)
    auto lo = std::lower_bound(b.begin(), b.end(), a[i] - s.tolerance_s);
    for (auto it = lo; it != b.end() && *it <= a[i] + s.tolerance_s; ++it)
      cand.push_back(SyncPair{i, static_cast<std::size_t>(it - b.begin()), *it - a[i]});
  }
  std::vector<SyncPair> out;
  std::vector<char> used_a(a.size(), 0), used_b(b.size(), 0);
  std::stable_sort(cand.begin(), cand.end(), [](const SyncPair& x, const SyncPair& y) { return std::abs(x.dt_s) < std::abs(y.dt_s); });
  for (const auto& c : cand) {
    if (used_a[c.a]) continue;
    if (s.one_to_one && used_b[c.b]) continue;
    used_a[c.a] = 1;
    used_b[c.b] = 1;
    out.push_back(c);
  }
  std::sort(out.begin(), out.end(), [](const SyncPair& x, const SyncPair& y) { return x.a < y.a; });
  if (stats) {
    SyncStats st;
    st.a_total = a.size();
    st.b_total = b.size();
    st.paired = out.size();
    st.a_dropped = a.size() - out.size();
    st.b_unused = b.size() - static_cast<std::size_t>(std::count(used_b.begin(), used_b.end(), 1));
    for (const auto& p : out) {
      st.mean_abs_dt_s += std::abs(p.dt_s);
      st.max_abs_dt_s = std::max(st.max_abs_dt_s, std::abs(p.dt_s));
    }
    if (!out.empty()) st.mean_abs_dt_s /= static_cast<double>(out.size());
    *stats = st;
  }
  return out;
}

Pose3 baseMotion(const Trajectory& traj, double t_from, double t_to) {
  if (!std::isfinite(t_from) || !std::isfinite(t_to)) throw InvalidInput("baseMotion: non-finite stamp");
  return poseAt(traj, t_to).inverse() * poseAt(traj, t_from);
}

PointCloud toBaseAt(const PointCloud& c, const Pose3& T_base_sensor, const Trajectory& traj, double t_sensor, double t_ref) {
  PointCloud out = transformCloud(c, baseMotion(traj, t_sensor, t_ref) * T_base_sensor);
  out.stamp = t_ref;
  out.frame_id = "base_link";
  return out;
}

}  // namespace vdbloc
