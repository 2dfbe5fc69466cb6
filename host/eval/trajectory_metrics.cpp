#include "vdbloc/eval/trajectory_metrics.hpp"

#include <nlohmann/json.hpp>

#include <Eigen/SVD>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>

#include "vdbloc/core/errors.hpp"

namespace vdbloc {

namespace {
constexpr double kRadToDeg = 180.0 / M_PI;
}

std::vector<PosePair> associateByStamp(const Trajectory& est, const Trajectory& gt, double max_dt_s) {
  if (!(max_dt_s >= 0.0)) throw InvalidInput("associateByStamp: max_dt_s must be >= 0");
  for (const auto* tr : {&est, &gt})
    for (const auto& p : *tr)
      if (!std::isfinite(p.stamp)) throw InvalidInput("associateByStamp: non-finite time stamp");
  // Ground-truth stamps sorted (index order) for binary search.
  std::vector<std::size_t> order(gt.size());
  std::iota(order.begin(), order.end(), 0);
  std::sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) { return gt[a].stamp < gt[b].stamp; });

  struct Cand {
    double dt;
    std::size_t e, g;
  };
  std::vector<Cand> cands;
  cands.reserve(est.size());
  for (std::size_t e = 0; e < est.size(); ++e) {
    const double t = est[e].stamp;
    auto it = std::lower_bound(order.begin(), order.end(), t,
                               [&](std::size_t g, double v) { return gt[g].stamp < v; });
    double best = std::numeric_limits<double>::infinity();
    std::size_t bg = 0;
    for (auto c : {it, it == order.begin() ? order.end() : std::prev(it)}) {
      if (c == order.end()) continue;
      const double d = std::abs(gt[*c].stamp - t);
      if (d < best) best = d, bg = *c;
    }
    if (best <= max_dt_s) cands.push_back({best, e, bg});
  }
  // Each ground-truth pose at most once: the closest estimate wins.
  std::stable_sort(cands.begin(), cands.end(), [](const Cand& a, const Cand& b) { return a.dt < b.dt; });
  std::vector<char> used(gt.size(), 0);
  std::vector<std::pair<std::size_t, std::size_t>> kept;
  for (const auto& c : cands)
    if (!used[c.g]) used[c.g] = 1, kept.emplace_back(c.e, c.g);
  std::sort(kept.begin(), kept.end(), [&](const auto& a, const auto& b) {
    return est[a.first].stamp < est[b.first].stamp || (est[a.first].stamp == est[b.first].stamp && a.first < b.first);
  });
  std::vector<PosePair> out;
  out.reserve(kept.size());
  for (const auto& [e, g] : kept) out.push_back({est[e].stamp, est[e].T, gt[g].T});
  return out;
}

Pose3 umeyamaAlignment(const std::vector<Eigen::Vector3d>& src, const std::vector<Eigen::Vector3d>& dst) {
  if (src.size() != dst.size()) throw InvalidInput("umeyamaAlignment: point sets differ in size");
  if (src.size() < 3) throw InvalidInput("umeyamaAlignment: needs at least 3 matched positions");
  const std::size_t n = src.size();
  Eigen::Vector3d ms = Eigen::Vector3d::Zero(), md = Eigen::Vector3d::Zero();
  for (std::size_t i = 0; i < n; ++i) ms += src[i], md += dst[i];
  ms /= double(n);
  md /= double(n);
  Eigen::Matrix3d S = Eigen::Matrix3d::Zero();  // cross-covariance dst x src
  for (std::size_t i = 0; i < n; ++i) S += (dst[i] - md) * (src[i] - ms).transpose();
  S /= double(n);
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(S, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d D = Eigen::Matrix3d::Identity();
  if (svd.matrixU().determinant() * svd.matrixV().determinant() < 0) D(2, 2) = -1;
  Pose3 T = Pose3::Identity();
  T.linear() = svd.matrixU() * D * svd.matrixV().transpose();
  T.translation() = md - T.linear() * ms;
  return T;
}

ErrorStats computeStats(std::vector<double> v) {
  ErrorStats s;
  s.count = v.size();
  if (v.empty()) return s;
  double sum = 0, sq = 0;
  for (double x : v) sum += x, sq += x * x;
  const double n = double(v.size());
  s.mean = sum / n;
  s.rmse = std::sqrt(sq / n);
  double var = 0;
  for (double x : v) var += (x - s.mean) * (x - s.mean);
  s.std = std::sqrt(var / n);
  std::sort(v.begin(), v.end());
  s.min = v.front();
  s.max = v.back();
  const std::size_t m = v.size() / 2;
  s.median = v.size() % 2 ? v[m] : 0.5 * (v[m - 1] + v[m]);
  return s;
}

double headingOf(const Pose3& T) {
  const Eigen::Matrix3d R = T.rotation();
  return std::atan2(R(1, 0), R(0, 0));
}

double wrapAngle(double a) {
  a = std::fmod(a + M_PI, 2.0 * M_PI);
  if (a <= 0) a += 2.0 * M_PI;
  return a - M_PI;
}

TrajectoryMetrics evaluateTrajectory(const Trajectory& est, const Trajectory& gt, const TrajectoryMetricsSettings& s) {
  if (s.rpe_delta < 1) throw InvalidInput("evaluateTrajectory: rpe_delta must be >= 1");
  if (!(s.success_trans_m >= 0) || !(s.success_rot_deg >= 0))
    throw InvalidInput("evaluateTrajectory: success_trans_m and success_rot_deg must be >= 0 (not NaN)");
  if (est.empty()) throw InvalidInput("evaluateTrajectory: the estimate is empty");
  if (gt.empty()) throw InvalidInput("evaluateTrajectory: the ground truth is empty");
  TrajectoryMetrics m;
  m.est_count = est.size();
  m.gt_count = gt.size();
  m.success_trans_m = s.success_trans_m;
  m.success_rot_deg = s.success_rot_deg;
  const auto pairs = associateByStamp(est, gt, s.max_dt_s);
  m.matched = pairs.size();
  if (pairs.empty())
    throw InvalidInput("evaluateTrajectory: no estimate stamp lies within " + std::to_string(s.max_dt_s) +
                       " s of a ground-truth stamp (estimate " + std::to_string(est.front().stamp) + ".." +
                       std::to_string(est.back().stamp) + ", ground truth " + std::to_string(gt.front().stamp) +
                       ".." + std::to_string(gt.back().stamp) + ")");
  if (s.align) {
    std::vector<Eigen::Vector3d> src, dst;
    for (const auto& p : pairs) src.push_back(p.T_est.translation()), dst.push_back(p.T_gt.translation());
    m.T_gt_est = umeyamaAlignment(src, dst);
    m.aligned = true;
  }
  std::vector<double> pos, rot, head;
  std::size_t ok = 0;
  for (const auto& p : pairs) {
    const Pose3 Te = m.T_gt_est * p.T_est;
    const Pose3 E = p.T_gt.inverse() * Te;
    const double et = E.translation().norm();
    const double er = rotationAngle(E) * kRadToDeg;
    pos.push_back(et);
    rot.push_back(er);
    head.push_back(std::abs(wrapAngle(headingOf(Te) - headingOf(p.T_gt))) * kRadToDeg);
    if (et <= s.success_trans_m && er <= s.success_rot_deg) ++ok;
    m.stamps.push_back(p.stamp);
  }
  m.position_errors = pos;
  m.rotation_errors = rot;
  m.ate_m = computeStats(pos);
  m.rotation_deg = computeStats(std::move(rot));
  m.heading_deg = computeStats(std::move(head));
  m.success_rate = double(ok) / double(pairs.size());

  // RPE over consecutive non-overlapping pairs (i, i + delta), as evo does by default.
  std::vector<double> rt, rr;
  for (std::size_t i = 0; i + std::size_t(s.rpe_delta) < pairs.size(); i += std::size_t(s.rpe_delta)) {
    const std::size_t j = i + std::size_t(s.rpe_delta);
    const Pose3 dgt = pairs[i].T_gt.inverse() * pairs[j].T_gt;
    const Pose3 dest = pairs[i].T_est.inverse() * pairs[j].T_est;
    const Pose3 E = dgt.inverse() * dest;
    rt.push_back(E.translation().norm());
    rr.push_back(rotationAngle(E) * kRadToDeg);
  }
  m.rpe_trans_m = computeStats(std::move(rt));
  m.rpe_rot_deg = computeStats(std::move(rr));
  return m;
}

std::string toJson(const TrajectoryMetrics& m) {
  nlohmann::json j{{"ate_rmse_m", m.ate_m.rmse},
                   {"ate_mean_m", m.ate_m.mean},
                   {"ate_median_m", m.ate_m.median},
                   {"ate_max_m", m.ate_m.max},
                   {"ate_std_m", m.ate_m.std},
                   {"rpe_trans_m", m.rpe_trans_m.rmse},
                   {"rpe_trans_mean_m", m.rpe_trans_m.mean},
                   {"rpe_rot_deg", m.rpe_rot_deg.rmse},
                   {"rpe_rot_mean_deg", m.rpe_rot_deg.mean},
                   {"heading_rmse_deg", m.heading_deg.rmse},
                   {"rotation_rmse_deg", m.rotation_deg.rmse},
                   {"success_rate", m.success_rate},
                   {"success_trans_m", m.success_trans_m},
                   {"success_rot_deg", m.success_rot_deg},
                   {"matched", m.matched},
                   {"est_count", m.est_count},
                   {"gt_count", m.gt_count},
                   {"aligned", m.aligned}};
  return j.dump();
}

}  // namespace vdbloc
