// KNN scan-matching localization (stages 1-4, see knn.hpp), planar segment simulator, experiments.
#include "vdbloc/twod/knn.hpp"

#include <nlohmann/json.hpp>
#include <unistd.h>
#include <yaml-cpp/yaml.h>

#include <Eigen/Dense>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>

#include "vdbloc/core/errors.hpp"

namespace vdbloc::twod {

const char* toString(KnnMetric m) {
  switch (m) {
    case KnnMetric::Euclidean: return "euclidean";
    case KnnMetric::Mahalanobis: return "mahalanobis";
    default: return "manhattan";
  }
}
KnnMetric knnMetricFromString(const std::string& s) {
  if (s == "euclidean") return KnnMetric::Euclidean;
  if (s == "mahalanobis") return KnnMetric::Mahalanobis;
  if (s == "manhattan") return KnnMetric::Manhattan;
  throw InvalidInput("unknown KNN metric '" + s + "' (euclidean, mahalanobis, manhattan)");
}

KnnSettings KnnSettings::fromYaml(const std::string& path) {
  YAML::Node y;
  try {
    y = YAML::LoadFile(path);
  } catch (const std::exception& e) {
    throw ConfigError(path + ": cannot parse KNN YAML: " + e.what());
  }
  KnnSettings s;
  if (!y || y.IsNull()) return s;
  if (!y.IsMap()) throw ConfigError(path + ": KNN config must be a mapping");
  for (const auto& kv : y) {
    const auto k = kv.first.as<std::string>();
    try {
      if (k == "min_range_m") s.min_range_m = kv.second.as<double>();
      else if (k == "max_range_m") s.max_range_m = kv.second.as<double>();
      else if (k == "inlier_m") s.inlier_m = kv.second.as<double>();
      else if (k == "accuracy_threshold") s.accuracy_threshold = kv.second.as<double>();
      else if (k == "rotation_step_deg") s.rotation_step_deg = kv.second.as<double>();
      else if (k == "rotation_search_deg") s.rotation_search_deg = kv.second.as<double>();
      else if (k == "min_std_m") s.min_std_m = kv.second.as<double>();
      else if (k == "icp_iterations") s.icp_iterations = kv.second.as<int>();
      else if (k == "icp_max_corr_m") s.icp_max_corr_m = kv.second.as<double>();
      else if (k == "min_matched_beams") s.min_matched_beams = kv.second.as<int>();
      else if (k == "refine_candidates") s.refine_candidates = kv.second.as<int>();
      else if (k == "min_overlap") s.min_overlap = kv.second.as<double>();
      else throw ConfigError(path + ": unknown key '" + k + "'");
    } catch (const YAML::Exception&) {
      throw ConfigError(path + ": key '" + k + "' has a bad value");
    }
  }
  if (!(s.max_range_m > s.min_range_m) || !(s.rotation_step_deg > 0) || !(s.inlier_m > 0))
    throw ConfigError(path + ": inconsistent KNN settings");
  return s;
}

// ----------------------------------------------------------------------------------------- nodes
KnnNode KnnLocalizer::buildNode(const Pose2& pose, const std::vector<RangeScan>& scans) {
  if (scans.empty()) throw InvalidInput("KnnLocalizer::buildNode: no reference scans");
  KnnNode n;
  n.pose = pose;
  n.angle_min_rad = scans[0].angle_min_rad;
  n.angle_increment_rad = scans[0].angle_increment_rad;
  const std::size_t B = scans[0].ranges.size();
  if (B == 0 || !(n.angle_increment_rad > 0)) throw InvalidInput("KnnLocalizer::buildNode: empty scan or bad angle grid");
  for (const auto& s : scans)
    if (s.ranges.size() != B || std::abs(s.angle_min_rad - n.angle_min_rad) > 1e-9 ||
        std::abs(s.angle_increment_rad - n.angle_increment_rad) > 1e-12)
      throw InvalidInput("KnnLocalizer::buildNode: reference scans on different angle grids");
  const float nan = std::numeric_limits<float>::quiet_NaN();
  n.mean_range.assign(B, nan);
  n.std_range.assign(B, nan);
  n.px.assign(B, nan);
  n.py.assign(B, nan);
  for (std::size_t b = 0; b < B; ++b) {
    double sum = 0, sum2 = 0;
    int c = 0;
    for (const auto& s : scans) {
      const float r = s.ranges[b];
      if (!std::isfinite(r) || r <= 0) continue;
      sum += r;
      sum2 += static_cast<double>(r) * r;
      ++c;
    }
    if (c * 2 < static_cast<int>(scans.size()) || c == 0) continue;  // valid in fewer than half: unreliable
    const double m = sum / c;
    const double a = n.angle_min_rad + static_cast<double>(b) * n.angle_increment_rad;
    n.mean_range[b] = static_cast<float>(m);
    n.std_range[b] = static_cast<float>(c > 1 ? std::sqrt(std::max(0.0, (sum2 - c * m * m) / (c - 1))) : 0.0);
    n.px[b] = static_cast<float>(m * std::cos(a));
    n.py[b] = static_cast<float>(m * std::sin(a));
  }
  return n;
}

namespace {
struct Match {
  double score = std::numeric_limits<double>::infinity();
  double accuracy = 0;
  int beams = 0;
  double dx = 0, dy = 0;  // mean (q - p) in the node frame
  double rot = 0;
};

// Stage 1 of the scan, once: valid beams (range filter), their angle and Cartesian point.
struct PreScan {
  std::vector<double> a, x, y;
};
PreScan preprocess(const RangeScan& s, const KnnSettings& st) {
  PreScan p;
  for (std::size_t i = 0; i < s.ranges.size(); ++i) {
    const float r = s.ranges[i];
    if (!std::isfinite(r) || r < st.min_range_m || r > st.max_range_m) continue;  // stage 1 range filter
    const double a = s.angle_min_rad + static_cast<double>(i) * s.angle_increment_rad;
    p.a.push_back(a);
    p.x.push_back(r * std::cos(a));
    p.y.push_back(r * std::sin(a));
  }
  return p;
}

// Stages 1-3 for one node and one rotation (scan rotated by rot into the node frame).
Match matchNode(const KnnNode& n, const PreScan& s, double rot, KnnMetric metric, const KnnSettings& st) {
  Match m;
  m.rot = rot;
  const std::size_t B = n.mean_range.size();
  const double period = 2 * M_PI / n.angle_increment_rad;
  const bool full_circle = static_cast<double>(B) >= period - 0.5;
  const double cr = std::cos(rot), sr = std::sin(rot);
  double sum = 0, sx = 0, sy = 0;
  int inl = 0, c = 0;
  for (std::size_t i = 0; i < s.a.size(); ++i) {
    // stage 1: the reference beam with the same angle (within a quarter step)
    double fj = (s.a[i] + rot - n.angle_min_rad) / n.angle_increment_rad;
    if (full_circle) {
      fj = std::fmod(fj, period);
      if (fj < -0.5) fj += period;
      if (fj >= static_cast<double>(B) - 0.5) fj -= period;
    }
    const long j = std::lround(fj);
    if (j < 0 || j >= static_cast<long>(B) || std::abs(fj - static_cast<double>(j)) > 0.25) continue;
    const auto ju = static_cast<std::size_t>(j);
    const float rr = n.mean_range[ju];
    if (!std::isfinite(rr) || rr < st.min_range_m || rr > st.max_range_m) continue;
    const double px = cr * s.x[i] - sr * s.y[i], py = sr * s.x[i] + cr * s.y[i];
    const double ex = n.px[ju] - px, ey = n.py[ju] - py;
    const double eu = std::hypot(ex, ey);
    double d = eu;  // stage 2
    if (metric == KnnMetric::Manhattan) d = std::abs(ex) + std::abs(ey);
    else if (metric == KnnMetric::Mahalanobis) d = eu / std::max<double>(st.min_std_m, n.std_range[ju]);
    sum += d;
    sx += ex;
    sy += ey;
    inl += eu < st.inlier_m;
    ++c;
  }
  if (c < st.min_matched_beams || c < st.min_overlap * static_cast<double>(s.a.size())) return m;
  m.beams = c;
  m.score = sum / c;  // stage 3: normalised by the matched beams (nodes see different beam counts)
  m.accuracy = static_cast<double>(inl) / c;
  m.dx = sx / c;
  m.dy = sy / c;
  return m;
}

// Refined stage 4: point-to-line ICP of the scan against the node's reference points. Returns the
// fitness (share of scan points within 3 cm of the reference surface after alignment), -1 on failure.
double icp2d(const KnnNode& n, const PreScan& src_scan, const KnnSettings& st, Pose2& T_node_robot) {
  struct Tgt {
    Eigen::Vector2d p, nrm;
  };
  const std::size_t B = n.px.size();
  std::vector<int> tgt_of_beam(B, -1);
  std::vector<Tgt> tgt;
  for (std::size_t b = 0; b < B; ++b) {
    if (!std::isfinite(n.px[b])) continue;
    // normal from the neighbouring reference beams (if they lie on the same surface)
    const std::size_t bp = (b + B - 1) % B, bn = (b + 1) % B;
    if (!std::isfinite(n.px[bp]) || !std::isfinite(n.px[bn])) continue;
    const Eigen::Vector2d p(n.px[b], n.py[b]), a(n.px[bp], n.py[bp]), c(n.px[bn], n.py[bn]);
    const Eigen::Vector2d t = c - a;
    if (t.norm() < 1e-6 || t.norm() > 0.3 + 0.05 * p.norm() || (a - p).norm() > 0.2 + 0.04 * p.norm()) continue;
    tgt_of_beam[b] = static_cast<int>(tgt.size());
    tgt.push_back({p, Eigen::Vector2d(-t.y() / t.norm(), t.x() / t.norm())});
  }
  if (src_scan.a.size() < 20 || tgt.size() < 20) return -1;
  const int W = 12;  // correspondence window (beams) around the direction of the point from the node
  Pose2 T = T_node_robot;
  double max_corr = st.icp_max_corr_m;
  auto residuals = [&](const Pose2& Tq, bool build, Eigen::Matrix3d& H, Eigen::Vector3d& g, int& used, int& fit) {
    const double c = std::cos(Tq.theta), sn = std::sin(Tq.theta);
    used = fit = 0;
    for (std::size_t i = 0; i < src_scan.a.size(); ++i) {
      const Eigen::Vector2d p(Tq.x + c * src_scan.x[i] - sn * src_scan.y[i], Tq.y + sn * src_scan.x[i] + c * src_scan.y[i]);
      const long jc = std::lround((std::atan2(p.y(), p.x()) - n.angle_min_rad) / n.angle_increment_rad);
      double best = max_corr * max_corr;
      int bi = -1;
      for (long j = jc - W; j <= jc + W; ++j) {
        const long jj = ((j % static_cast<long>(B)) + static_cast<long>(B)) % static_cast<long>(B);
        const int k = tgt_of_beam[static_cast<std::size_t>(jj)];
        if (k < 0) continue;
        const double d2 = (tgt[static_cast<std::size_t>(k)].p - p).squaredNorm();
        if (d2 < best) {
          best = d2;
          bi = k;
        }
      }
      if (bi < 0) continue;
      const auto& q = tgt[static_cast<std::size_t>(bi)];
      const double e = q.nrm.dot(p - q.p);
      fit += std::abs(e) < 0.03;
      ++used;
      if (!build) continue;
      const Eigen::Vector3d J(q.nrm.x(), q.nrm.y(), q.nrm.x() * -(p.y() - Tq.y) + q.nrm.y() * (p.x() - Tq.x));
      const double w = std::abs(e) < 0.02 ? 1.0 : 0.02 / std::abs(e);  // Huber
      H += w * J * J.transpose();
      g += w * J * e;
    }
  };
  for (int it = 0; it < st.icp_iterations; ++it) {
    Eigen::Matrix3d H = Eigen::Matrix3d::Zero();
    Eigen::Vector3d g = Eigen::Vector3d::Zero();
    int used, fit;
    residuals(T, true, H, g, used, fit);
    if (used < 20) return -1;
    H.diagonal() += Eigen::Vector3d::Constant(1e-9);
    const Eigen::Vector3d dx = -H.ldlt().solve(g);
    T = {T.x + dx[0], T.y + dx[1], normalizeAngle(T.theta + dx[2])};
    const bool small = dx.head<2>().norm() < 1e-5 && std::abs(dx[2]) < 1e-6;
    if (small && max_corr <= 0.1 + 1e-9) break;
    max_corr = std::max(0.1, 0.7 * max_corr);
  }
  Eigen::Matrix3d H;
  Eigen::Vector3d g;
  int used, fit;
  residuals(T, false, H, g, used, fit);
  T_node_robot = T;
  return static_cast<double>(fit) / static_cast<double>(src_scan.a.size());
}
}  // namespace

KnnResult KnnLocalizer::localize(const RangeScan& scan, KnnMetric metric) const {
  KnnResult res;
  if (nodes_.empty()) throw InvalidInput("KnnLocalizer::localize: no reference nodes");
  if (scan.ranges.empty()) throw InvalidInput("KnnLocalizer::localize: empty scan");
  const PreScan ps = preprocess(scan, s_);
  std::vector<Match> per_node(nodes_.size());
  for (std::size_t k = 0; k < nodes_.size(); ++k) per_node[k] = matchNode(nodes_[k], ps, 0.0, metric, s_);
  auto bestOf = [&] {
    int b = -1;
    for (std::size_t k = 0; k < per_node.size(); ++k)
      if (per_node[k].beams > 0 && (b < 0 || per_node[k].score < per_node[static_cast<std::size_t>(b)].score)) b = static_cast<int>(k);
    return b;
  };
  int best_node = bestOf();
  if (best_node < 0 || per_node[static_cast<std::size_t>(best_node)].accuracy < s_.accuracy_threshold) {
    // stage 3 rotation search in rotation_step_deg steps over +- rotation_search_deg
    const double step = s_.rotation_step_deg * M_PI / 180.0;
    const int K = static_cast<int>(std::floor(s_.rotation_search_deg / s_.rotation_step_deg + 1e-9));
    for (int r = -K; r <= K; ++r) {
      if (r == 0) continue;
      for (std::size_t k = 0; k < nodes_.size(); ++k) {
        const Match m = matchNode(nodes_[k], ps, r * step, metric, s_);
        if (m.beams > 0 && m.score < per_node[k].score) per_node[k] = m;
      }
    }
    best_node = bestOf();
  }
  if (best_node < 0) return res;
  const auto& best = per_node[static_cast<std::size_t>(best_node)];
  const auto& n = nodes_[static_cast<std::size_t>(best_node)];
  res.node = best_node;
  res.score = best.score;
  res.accuracy = best.accuracy;
  res.rotation_rad = best.rot;
  res.matched_beams = best.beams;
  // stage 4 (original): node position + mean displacement of the matched pairs
  res.pose_original = n.pose * Pose2(best.dx, best.dy, best.rot);
  res.pose_refined = res.pose_original;
  // refined stage 4: ICP against the refine_candidates best local maps, the best fitness wins
  std::vector<std::size_t> order;
  for (std::size_t k = 0; k < per_node.size(); ++k)
    if (per_node[k].beams > 0) order.push_back(k);
  std::sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) { return per_node[a].score < per_node[b].score; });
  double best_fit = -1;
  for (std::size_t c = 0; c < order.size() && static_cast<int>(c) < std::max(1, s_.refine_candidates); ++c) {
    const auto& m = per_node[order[c]];
    Pose2 T(m.dx, m.dy, m.rot);
    const double fit = icp2d(nodes_[order[c]], ps, s_, T);
    if (fit > best_fit) {
      best_fit = fit;
      res.pose_refined = nodes_[order[c]].pose * T;
      res.refined_node = static_cast<int>(order[c]);
    }
  }
  res.icp_converged = best_fit >= 0;
  res.icp_fitness = best_fit;
  return res;
}

void KnnLocalizer::save(const std::string& path) const {
  nlohmann::json j;
  j["format"] = "vdbloc-knn-reference-1";
  for (const auto& n : nodes_) {
    nlohmann::json a;
    a["pose"] = {n.pose.x, n.pose.y, n.pose.theta};
    a["angle_min_rad"] = n.angle_min_rad;
    a["angle_increment_rad"] = n.angle_increment_rad;
    auto arr = [](const std::vector<float>& v) {
      nlohmann::json o = nlohmann::json::array();
      for (float x : v) o.push_back(std::isfinite(x) ? nlohmann::json(x) : nlohmann::json(nullptr));
      return o;
    };
    a["mean_range"] = arr(n.mean_range);
    a["std_range"] = arr(n.std_range);
    j["nodes"].push_back(a);
  }
  const std::string tmp = path + ".tmp" + std::to_string(::getpid());
  {
    std::ofstream f(tmp);
    if (!f) throw IoError(path, "cannot open for writing");
    f << j.dump();
    if (!f) throw IoError(path, "write failed");
  }
  std::error_code ec;
  std::filesystem::rename(tmp, path, ec);
  if (ec) throw IoError(path, "rename failed: " + ec.message());
}

KnnLocalizer KnnLocalizer::load(const std::string& path, KnnSettings s) {
  std::ifstream f(path);
  if (!f) throw IoError(path, "cannot open KNN reference file");
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(f);
  } catch (const std::exception& e) {
    throw IoError(path, std::string("not valid JSON: ") + e.what());
  }
  if (j.value("format", "") != "vdbloc-knn-reference-1") throw IoError(path, "not a vdbloc KNN reference file");
  KnnLocalizer loc(s);
  try {
    for (const auto& a : j.at("nodes")) {
      KnnNode n;
      n.pose = {a.at("pose")[0].get<double>(), a.at("pose")[1].get<double>(), a.at("pose")[2].get<double>()};
      n.angle_min_rad = a.at("angle_min_rad").get<double>();
      n.angle_increment_rad = a.at("angle_increment_rad").get<double>();
      auto rd = [](const nlohmann::json& v) {
        std::vector<float> o;
        for (const auto& x : v) o.push_back(x.is_null() ? std::numeric_limits<float>::quiet_NaN() : x.get<float>());
        return o;
      };
      n.mean_range = rd(a.at("mean_range"));
      n.std_range = rd(a.at("std_range"));
      if (n.std_range.size() != n.mean_range.size()) throw IoError(path, "mean_range and std_range differ in length");
      for (std::size_t b = 0; b < n.mean_range.size(); ++b) {
        const double ang = n.angle_min_rad + static_cast<double>(b) * n.angle_increment_rad;
        n.px.push_back(static_cast<float>(n.mean_range[b] * std::cos(ang)));
        n.py.push_back(static_cast<float>(n.mean_range[b] * std::sin(ang)));
      }
      loc.addNode(std::move(n));
    }
  } catch (const nlohmann::json::exception& e) {
    throw IoError(path, std::string("malformed KNN reference: ") + e.what());
  }
  if (loc.nodes().empty()) throw IoError(path, "no nodes");
  return loc;
}

// ------------------------------------------------------------------------------------ simulator
void World2::addBox(double x0, double y0, double x1, double y1) {
  segments.push_back({x0, y0, x1, y0});
  segments.push_back({x1, y0, x1, y1});
  segments.push_back({x1, y1, x0, y1});
  segments.push_back({x0, y1, x0, y0});
}

World2 World2::knnRoom() {
  World2 w;
  w.addBox(0, 0, 12, 4);        // walls of the 12 m x 4 m room
  w.addBox(0.0, 3.3, 1.2, 4.0); // cupboard
  w.addBox(2.5, 0.0, 3.7, 0.6); // desk
  w.addBox(4.6, 3.5, 5.4, 4.0); // shelf
  w.addBox(6.8, 0.0, 7.2, 0.4); // pillar
  w.addBox(8.5, 3.2, 9.7, 4.0); // table
  w.addBox(10.6, 0.0, 12.0, 0.7);// cabinet
  w.addBox(5.9, 1.0, 6.2, 1.3); // bin
  return w;
}

double World2::cast(double x, double y, double ang) const {
  const double dx = std::cos(ang), dy = std::sin(ang);
  double best = std::numeric_limits<double>::infinity();
  for (const auto& s : segments) {
    const double ex = s.x1 - s.x0, ey = s.y1 - s.y0;
    const double den = dx * ey - dy * ex;
    if (std::abs(den) < 1e-12) continue;
    const double wx = s.x0 - x, wy = s.y0 - y;
    const double t = (wx * ey - wy * ex) / den;
    const double u = (wx * dy - wy * dx) / den;
    if (t > 1e-9 && u >= 0 && u <= 1 && t < best) best = t;
  }
  return best;
}

RangeScan simulateScan(const World2& world, const Pose2& T, const SensorModel& sensor, const ScanNoise& noise,
                       std::mt19937_64& rng) {
  if (sensor.kind != SensorKind::Planar2D) throw InvalidInput("simulateScan: needs a planar 2D sensor model");
  sensor.validate();
  RangeScan s;
  s.angle_min_rad = sensor.azimuth(0);
  s.angle_increment_rad = sensor.columns > 1 ? sensor.azimuth(1) - sensor.azimuth(0) : 0.0;
  std::normal_distribution<double> n01;
  std::uniform_real_distribution<double> u01;
  const float nan = std::numeric_limits<float>::quiet_NaN();
  for (int i = 0; i < sensor.columns; ++i) {
    const double a = sensor.azimuth(i) + noise.angle_jitter_deg * M_PI / 180.0 * n01(rng);
    double r = world.cast(T.x, T.y, T.theta + a);
    if (!std::isfinite(r) || r > sensor.max_range_m || r < sensor.min_range_m || u01(rng) < noise.dropout_prob) {
      s.ranges.push_back(nan);
      continue;
    }
    r += (noise.sigma0_m + noise.sigma_rel * r) * n01(rng);
    s.ranges.push_back(static_cast<float>(r));
  }
  return s;
}

// ----------------------------------------------------------------------------------- experiments
std::vector<KnnTableRow> evaluateKnn(const KnnLocalizer& loc, const std::vector<KnnSample>& samples,
                                     const std::string& set_name) {
  std::vector<KnnTableRow> rows;
  const auto& bins = knnErrorBins();
  for (auto metric : {KnnMetric::Euclidean, KnnMetric::Mahalanobis, KnnMetric::Manhattan}) {
    KnnTableRow row;
    row.metric = toString(metric);
    row.set = set_name;
    row.within_original.assign(bins.size(), 0.0);
    row.within_refined.assign(bins.size(), 0.0);
    double t_ms = 0;
    for (const auto& s : samples) {
      const auto t0 = std::chrono::steady_clock::now();
      const auto r = loc.localize(s.scan, metric);
      t_ms += std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
      ++row.samples;
      if (r.node < 0) continue;
      row.classification += r.node == s.nearest_node;
      const double eo = std::hypot(r.pose_original.x - s.truth.x, r.pose_original.y - s.truth.y);
      const double er = std::hypot(r.pose_refined.x - s.truth.x, r.pose_refined.y - s.truth.y);
      row.mean_err_original_m += eo;
      row.mean_err_refined_m += er;
      row.mean_yaw_err_refined_deg += std::abs(normalizeAngle(r.pose_refined.theta - s.truth.theta)) * 180 / M_PI;
      for (std::size_t b = 0; b < bins.size(); ++b) {
        row.within_original[b] += eo <= bins[b] + 1e-12;
        row.within_refined[b] += er <= bins[b] + 1e-12;
      }
    }
    if (row.samples > 0) {
      const double n = row.samples;
      row.classification /= n;
      row.mean_err_original_m /= n;
      row.mean_err_refined_m /= n;
      row.mean_yaw_err_refined_deg /= n;
      row.mean_time_ms = t_ms / n;
      for (auto& v : row.within_original) v /= n;
      for (auto& v : row.within_refined) v /= n;
    }
    rows.push_back(row);
  }
  return rows;
}

KnnExperiment runKnnRoomExperiment(const KnnRoomSetup& su, const KnnSettings& settings, const SensorModel& sensor,
                                   const ScanNoise& noise) {
  if (su.nodes < 1 || su.reference_scans < 1) throw InvalidInput("runKnnRoomExperiment: need nodes and reference scans");
  // knn room --tests -1|0 and --sigma-rel -1|nan exited 0 (empty test sets, NaN or sign-flipped
  // noise); --nodes 100000 placed nodes kilometres outside the 12 m room and ran for hours.
  if (su.reference_tests < 1 || su.nonref_tests < 1) throw InvalidInput("runKnnRoomExperiment: test counts must be >= 1");
  if (!(noise.sigma0_m >= 0) || !(noise.sigma_rel >= 0) || !(noise.angle_jitter_deg >= 0) || !std::isfinite(noise.sigma0_m) ||
      !std::isfinite(noise.sigma_rel) || !std::isfinite(noise.angle_jitter_deg) || !(noise.dropout_prob >= 0 && noise.dropout_prob < 1))
    throw InvalidInput("runKnnRoomExperiment: noise sigmas must be finite and >= 0, dropout_prob in [0, 1)");
  if (!(su.node_spacing_m > 0) || !(double(su.nodes - 1) * su.node_spacing_m < 12.0))
    throw InvalidInput("runKnnRoomExperiment: " + std::to_string(su.nodes) + " nodes " + std::to_string(su.node_spacing_m) +
                       " m apart do not fit on the centre line of the 12 m room");
  const World2 world = World2::knnRoom();
  std::mt19937_64 rng(su.seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  KnnExperiment ex{KnnLocalizer(settings), {}};
  // nodes on the centre line y = 2, centred along x
  const double x0 = 6.0 - 0.5 * (su.nodes - 1) * su.node_spacing_m;
  std::vector<Pose2> nodes;
  for (int k = 0; k < su.nodes; ++k) nodes.push_back({x0 + k * su.node_spacing_m, 2.0, 0.0});
  for (const auto& p : nodes) {
    std::vector<RangeScan> refs;
    for (int i = 0; i < su.reference_scans; ++i) refs.push_back(simulateScan(world, p, sensor, noise, rng));
    ex.localizer.addNode(KnnLocalizer::buildNode(p, refs));
  }
  auto nearest = [&](const Pose2& p) {
    int b = 0;
    for (std::size_t k = 1; k < nodes.size(); ++k)
      if (std::hypot(nodes[k].x - p.x, nodes[k].y - p.y) < std::hypot(nodes[static_cast<std::size_t>(b)].x - p.x, nodes[static_cast<std::size_t>(b)].y - p.y))
        b = static_cast<int>(k);
    return b;
  };
  auto makeSet = [&](int per_node, double dx, double dy, double dyaw_deg) {
    std::vector<KnnSample> out;
    for (const auto& p : nodes)
      for (int i = 0; i < per_node; ++i) {
        Pose2 t = p;
        if (dx > 0 || dy > 0) {
          if (dx == dy) {  // disc of radius dx
            const double r = dx * std::sqrt(0.5 * (u(rng) + 1.0)), a = M_PI * u(rng);
            t.x += r * std::cos(a);
            t.y += r * std::sin(a);
          } else {
            t.x += dx * u(rng);
            t.y += dy * u(rng);
          }
        }
        t.theta = normalizeAngle(dyaw_deg * M_PI / 180.0 * u(rng));
        out.push_back({simulateScan(world, t, sensor, noise, rng), t, nearest(t)});
      }
    return out;
  };
  const auto ref = makeSet(su.reference_tests, 0, 0, 0);
  const auto near = makeSet(su.nonref_tests, su.near_offset_m, su.near_offset_m, su.near_yaw_deg);
  const auto between = makeSet(su.nonref_tests, su.between_dx_m, su.between_dy_m, su.between_yaw_deg);
  for (auto& r : evaluateKnn(ex.localizer, ref, "reference")) ex.rows.push_back(r);
  for (auto& r : evaluateKnn(ex.localizer, near, "non-reference near")) ex.rows.push_back(r);
  for (auto& r : evaluateKnn(ex.localizer, between, "non-reference between")) ex.rows.push_back(r);
  return ex;
}

RangeScan toRangeScan(const LaserScan2D& s, double max_range_m) {
  RangeScan r;
  r.angle_min_rad = s.angle_min_rad;
  r.angle_increment_rad = s.angle_increment_rad;
  r.ranges = s.ranges;
  for (auto& v : r.ranges)
    if (!(v > 0) || v >= max_range_m) v = std::numeric_limits<float>::quiet_NaN();
  return r;
}

KnnExperiment runKnnLogExperiment(const CarmenLog& log, const KnnLogSetup& su, const KnnSettings& st) {
  // knn log --spacing 0/nan, --max-range 0/-5/nan and --max-samples -1 ran to exit 0 with
  // meaningless tables (every scan a node, every beam invalid, no samples).
  if (!(su.spacing_m > 0) || !std::isfinite(su.spacing_m)) throw InvalidInput("runKnnLogExperiment: spacing_m must be > 0 (finite)");
  if (su.max_samples < 1) throw InvalidInput("runKnnLogExperiment: max_samples must be >= 1");
  if (!(st.min_range_m >= 0) || !(st.max_range_m > st.min_range_m))
    throw InvalidInput("runKnnLogExperiment: need 0 <= min_range_m < max_range_m");
  if (log.scans.empty()) throw InvalidInput(log.path + ": no scans");
  const double htol = su.heading_tol_deg * M_PI / 180.0;
  auto compatible = [&](const Pose2& a, const Pose2& b) { return std::abs(normalizeAngle(a.theta - b.theta)) <= htol; };
  std::vector<std::size_t> node_scan;
  for (std::size_t i = 0; i < log.scans.size(); ++i) {
    if (!log.scans[i].has_pose) throw InvalidInput(log.path + ": scans need poses for the KNN log experiment");
    const auto& p = log.scans[i].laser_pose;
    bool near = false;
    for (auto k : node_scan) {
      const auto& q = log.scans[k].laser_pose;
      near |= std::hypot(q.x - p.x, q.y - p.y) < su.spacing_m && compatible(p, q);
    }
    if (!near) node_scan.push_back(i);
  }
  KnnExperiment ex{KnnLocalizer(st), {}};
  std::vector<KnnSample> ref_tests, nonref;
  std::vector<std::vector<RangeScan>> refs(node_scan.size());
  std::vector<int> ref_count(node_scan.size(), 0);
  for (std::size_t i = 0; i < log.scans.size(); ++i) {
    const auto& p = log.scans[i].laser_pose;
    int b = -1;
    double bd = 1e18;
    for (std::size_t k = 0; k < node_scan.size(); ++k) {
      const auto& q = log.scans[node_scan[k]].laser_pose;
      const double d = std::hypot(q.x - p.x, q.y - p.y);
      if (d < bd && compatible(p, q)) {
        bd = d;
        b = static_cast<int>(k);
      }
    }
    if (b < 0) continue;
    const auto bk = static_cast<std::size_t>(b);
    const double dyaw = std::abs(normalizeAngle(p.theta - log.scans[node_scan[bk]].laser_pose.theta)) * 180 / M_PI;
    const RangeScan rs = toRangeScan(log.scans[i], st.max_range_m);
    if (i == node_scan[bk]) {
      refs[bk].push_back(rs);
    } else if (bd <= su.ref_radius_m && dyaw <= su.ref_yaw_deg) {
      if (ref_count[bk]++ % 2 == 0) refs[bk].push_back(rs);
      else ref_tests.push_back({rs, p, b});
    } else if (bd <= su.nonref_radius_m) {
      nonref.push_back({rs, p, b});
    }
  }
  for (std::size_t k = 0; k < node_scan.size(); ++k) ex.localizer.addNode(KnnLocalizer::buildNode(log.scans[node_scan[k]].laser_pose, refs[k]));
  auto thin = [&](std::vector<KnnSample>& v) {
    if (static_cast<int>(v.size()) <= su.max_samples) return;
    std::vector<KnnSample> o;
    for (int i = 0; i < su.max_samples; ++i) o.push_back(v[static_cast<std::size_t>(i) * v.size() / static_cast<std::size_t>(su.max_samples)]);
    v.swap(o);
  };
  thin(ref_tests);
  thin(nonref);
  if (!ref_tests.empty())
    for (auto& r : evaluateKnn(ex.localizer, ref_tests, "reference")) ex.rows.push_back(r);
  for (auto& r : evaluateKnn(ex.localizer, nonref, "non-reference")) ex.rows.push_back(r);
  return ex;
}

}  // namespace vdbloc::twod
