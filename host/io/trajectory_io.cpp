#include "vdbloc/io/trajectory_io.hpp"

#include <cmath>
#include <cstdio>

#include "io_util.hpp"
#include "vdbloc/io/atomic_file.hpp"

namespace vdbloc {

using namespace io_detail;

const char* toString(TrajectoryFormat f) noexcept {
  switch (f) {
    case TrajectoryFormat::Tum: return "tum";
    case TrajectoryFormat::Kitti: return "kitti";
    case TrajectoryFormat::Balm: return "balm";
    default: return "auto";
  }
}

namespace {

bool isDataLine(std::string_view t) { return !t.empty() && t.front() != '#' && !(t.size() > 1 && t[0] == '/' && t[1] == '/'); }

// Tokens of a data line: whitespace or comma separated.
std::vector<std::string_view> tokens(std::string_view t) {
  if (t.find(',') != std::string_view::npos) return splitOn(t, ',');
  return splitWs(t);
}

TrajectoryFormat formatFromColumns(const std::string& path, std::size_t line, std::size_t n) {
  if (n == 8) return TrajectoryFormat::Tum;
  if (n == 12) return TrajectoryFormat::Kitti;
  if (n == 14) return TrajectoryFormat::Balm;
  throw IoError(path, "line " + std::to_string(line) + ": " + std::to_string(n) +
                          " columns: not a trajectory (TUM has 8, KITTI 12, BALM 14)");
}

TrajectoryFormat detect(const std::string& path, const std::string& bytes) {
  const std::string e = lowerExtension(path);
  if (e == ".tum") return TrajectoryFormat::Tum;
  if (e == ".kitti") return TrajectoryFormat::Kitti;
  LineReader lr{bytes};
  std::string_view line;
  while (lr.next(line)) {
    const auto t = trim(line);
    if (isDataLine(t)) return formatFromColumns(path, lr.line_no, tokens(t).size());
  }
  throw IoError(path, "no poses (empty trajectory file)");
}

// Re-orthonormalises a 3x3 block after checking it is a rotation within tolerance.
Pose3 poseFrom3x4(const std::string& path, std::size_t ln, const double* v, double tol) {
  Eigen::Matrix4d M = Eigen::Matrix4d::Identity();
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 4; ++c) M(r, c) = v[4 * r + c];
  const Eigen::Matrix3d R = M.block<3, 3>(0, 0);
  const double err = (R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff();
  if (!(err <= tol) || R.determinant() <= 0)
    throw IoError(path, "line " + std::to_string(ln) + ": the 3x3 block is not a rotation (max |R^T R - I| = " +
                            std::to_string(err) + ", det = " + std::to_string(R.determinant()) + ")");
  return orthonormalized(M);
}

}  // namespace

TrajectoryFormat detectTrajectoryFormat(const std::string& path) { return detect(path, readFileBytes(path)); }

Trajectory readTrajectory(const std::string& path, const TrajectoryReadOptions& o) {
  const std::string bytes = readFileBytes(path);
  Trajectory traj;
  TrajectoryFormat fmt = o.format;
  if (fmt == TrajectoryFormat::Auto) {
    LineReader lr{bytes};
    std::string_view line;
    bool any = false;
    while (!any && lr.next(line)) any = isDataLine(trim(line));
    if (!any) {
      if (o.allow_empty) return traj;
      throw IoError(path, "no poses (empty trajectory file)");
    }
    fmt = detect(path, bytes);
  }
  const std::size_t ncol = fmt == TrajectoryFormat::Tum ? 8 : fmt == TrajectoryFormat::Kitti ? 12 : 14;
  LineReader lr{bytes};
  std::string_view line;
  double vals[14];
  std::size_t prev_line = 0;
  while (lr.next(line)) {
    const auto t = trim(line);
    if (!isDataLine(t)) continue;
    const std::size_t ln = lr.line_no;
    const std::string where = "line " + std::to_string(ln) + ": ";
    const auto tok = tokens(t);
    if (tok.size() != ncol)
      throw IoError(path, where + std::to_string(tok.size()) + " columns, " + toString(fmt) + " needs " +
                              std::to_string(ncol));
    for (std::size_t k = 0; k < ncol; ++k) {
      if (!parseFloat(tok[k], vals[k]))
        throw IoError(path, where + "column " + std::to_string(k + 1) + " '" + std::string(tok[k].substr(0, 32)) +
                                "' is not a number");
      if (!std::isfinite(vals[k]))
        throw IoError(path, where + "column " + std::to_string(k + 1) + " is not finite (" + std::string(tok[k]) + ")");
    }
    StampedPose sp;
    if (fmt == TrajectoryFormat::Tum) {
      sp.stamp = vals[0];
      Eigen::Quaterniond q(vals[7], vals[4], vals[5], vals[6]);  // w x y z
      const double nq = q.norm();
      if (!(std::abs(nq - 1.0) <= o.quaternion_tolerance))
        throw IoError(path, where + "quaternion norm " + std::to_string(nq) + " is not 1 (tolerance " +
                                std::to_string(o.quaternion_tolerance) + ")");
      q.normalize();
      sp.T.linear() = q.toRotationMatrix();
      sp.T.translation() = Eigen::Vector3d(vals[1], vals[2], vals[3]);
    } else if (fmt == TrajectoryFormat::Kitti) {
      sp.stamp = static_cast<double>(traj.size()) * o.kitti_dt_s;
      sp.T = poseFrom3x4(path, ln, vals, o.rotation_tolerance);
    } else {
      if (vals[0] < 0 || vals[0] != std::floor(vals[0]))
        throw IoError(path, where + "index '" + std::string(tok[0]) + "' is not a non-negative integer");
      sp.stamp = vals[1];
      sp.T = poseFrom3x4(path, ln, vals + 2, o.rotation_tolerance);
    }
    if (o.require_increasing_stamps && !traj.empty() && !(sp.stamp > traj.back().stamp)) {
      char buf[160];
      std::snprintf(buf, sizeof(buf), "stamp %.9f is not after the previous stamp %.9f (line %zu)", sp.stamp,
                    traj.back().stamp, prev_line);
      throw IoError(path, where + buf);
    }
    // Finite but absurd positions (1e300 m) were accepted; localize then propagated them into NaN
    // metrics and failed after writing its outputs ("type must be number, but is null").
    if (!(sp.T.translation().cwiseAbs().maxCoeff() <= 1e9))
      throw IoError(path, where + "position beyond 1e9 m (wrong units?)");
    prev_line = ln;
    traj.push_back(sp);
  }
  if (traj.empty() && !o.allow_empty) throw IoError(path, "no poses (empty trajectory file)");
  return traj;
}

namespace {
void checkWritable(const std::string& path, const Trajectory& traj) {
  for (std::size_t i = 0; i < traj.size(); ++i) {
    if (!std::isfinite(traj[i].stamp) || !traj[i].T.matrix().allFinite())
      throw InvalidInput(path + ": pose " + std::to_string(i) + " is not finite");
  }
}
void putNumber(std::string& out, double v) {
  char buf[40];
  std::snprintf(buf, sizeof(buf), "%.9g", v);
  out += buf;
}
}  // namespace

void writeTrajectoryTum(const std::string& path, const Trajectory& traj) {
  checkWritable(path, traj);
  std::string out = "# timestamp tx ty tz qx qy qz qw\n";
  char buf[64];
  for (const auto& p : traj) {
    Eigen::Quaterniond q(p.T.linear());
    q.normalize();
    if (q.w() < 0) q.coeffs() = -q.coeffs();  // canonical sign
    std::snprintf(buf, sizeof(buf), "%.9f", p.stamp);
    out += buf;
    const Eigen::Vector3d t = p.T.translation();
    for (double v : {t.x(), t.y(), t.z(), q.x(), q.y(), q.z(), q.w()}) { out += ' '; putNumber(out, v); }
    out += '\n';
  }
  writeFileAtomic(path, out);
}

void writeTrajectoryKitti(const std::string& path, const Trajectory& traj) {
  checkWritable(path, traj);
  std::string out;
  for (const auto& p : traj) {
    const Eigen::Matrix4d M = p.T.matrix();
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 4; ++c) {
        if (r || c) out += ' ';
        putNumber(out, M(r, c));
      }
    out += '\n';
  }
  writeFileAtomic(path, out);
}

void writeTrajectory(const std::string& path, const Trajectory& traj, TrajectoryFormat format) {
  if (format == TrajectoryFormat::Balm) throw InvalidInput(path + ": writing BALM poses.txt is not supported (use TUM)");
  const bool kitti = format == TrajectoryFormat::Kitti || (format == TrajectoryFormat::Auto && lowerExtension(path) == ".kitti");
  if (kitti) writeTrajectoryKitti(path, traj);
  else writeTrajectoryTum(path, traj);
}

double pathLength(const Trajectory& traj) noexcept {
  double s = 0;
  for (std::size_t i = 1; i < traj.size(); ++i) s += (traj[i].T.translation() - traj[i - 1].T.translation()).norm();
  return s;
}

}  // namespace vdbloc
