// vdbloc convert IN OUT: point-cloud format/encoding conversion (optionally dropping NaN points,
// range-filtering and voxel-downsampling on the way), or trajectory conversion (TUM <-> KITTI;
// BALM poses.txt in). Output is written atomically.
#include <fmt/format.h>

#include <cmath>
#include <iostream>
#include <limits>
#include <memory>

#include "command.hpp"
#include "file_kind.hpp"
#include "vdbloc/core/errors.hpp"
#include "vdbloc/core/filters.hpp"
#include "vdbloc/io/point_cloud_io.hpp"
#include "vdbloc/io/trajectory_io.hpp"

namespace {
using namespace vdbloc;

struct Opts {
  std::string in, out, encoding = "default", trajectory_format;
  bool drop_non_finite = false, allow_empty = false, positions_only = false, quiet = false;
  double voxel_m = 0.0, min_range_m = 0.0, max_range_m = 0.0;
};

CloudEncoding parseEncoding(const std::string& s) {
  if (s == "default") return CloudEncoding::Default;
  if (s == "ascii") return CloudEncoding::Ascii;
  if (s == "binary" || s == "binary_little_endian") return CloudEncoding::Binary;
  if (s == "binary_compressed") return CloudEncoding::BinaryCompressed;
  if (s == "binary_big_endian") return CloudEncoding::BinaryBigEndian;
  throw InvalidInput("convert: unknown --encoding '" + s +
                     "' (default, ascii, binary, binary_compressed, binary_big_endian)");
}

void run(const Opts& o) {
  // CLI11's NonNegativeNumber lets NaN through; a NaN range or voxel was silently skipped.
  if (std::isnan(o.voxel_m) || std::isnan(o.min_range_m) || std::isnan(o.max_range_m))
    throw InvalidInput("convert: --voxel, --min-range and --max-range must be numbers (got NaN)");
  if (cli::looksLikeTrajectory(o.in)) {
    // A trajectory written as TUM text under a point-cloud or map name (OUT.pcd) was a file that
    // every reader of that extension rejects.
    const std::string e = cli::lowerExt(o.out);
    if (e == ".pcd" || e == ".ply" || e == ".bin" || e == ".xyz" || e == ".nvdb")
      throw InvalidInput(o.out + ": " + o.in + " is a trajectory; write it as .tum, .kitti or .txt, not '" + e + "'");
    TrajectoryReadOptions ro;
    ro.allow_empty = o.allow_empty;
    const Trajectory t = readTrajectory(o.in, ro);
    std::string f = o.trajectory_format;
    if (f.empty()) {
      const std::string e = cli::lowerExt(o.out);
      f = e == ".kitti" ? "kitti" : "tum";
    }
    if (f == "tum") writeTrajectoryTum(o.out, t);
    else if (f == "kitti") writeTrajectoryKitti(o.out, t);
    else throw InvalidInput("convert: unknown --trajectory-format '" + f + "' (tum, kitti)");
    if (!o.quiet) std::cerr << fmt::format("{}: {} poses -> {} ({})\n", o.in, t.size(), o.out, f);
    return;
  }
  ReadOptions ro;
  ro.non_finite = o.drop_non_finite ? NonFinitePolicy::Drop : NonFinitePolicy::Error;
  ro.allow_empty = o.allow_empty;
  ro.read_attributes = !o.positions_only;
  CloudFileInfo info;
  PointCloud c = readPointCloud(o.in, ro, &info);
  const std::size_t n_in = c.size();
  if (o.min_range_m > 0 || o.max_range_m > 0)
    c = rangeFilter(c, o.min_range_m, o.max_range_m > 0 ? o.max_range_m : std::numeric_limits<double>::max());
  if (o.voxel_m > 0) c = voxelDownsample(c, o.voxel_m);
  WriteOptions wo;
  wo.encoding = parseEncoding(o.encoding);
  wo.allow_empty = o.allow_empty;
  writePointCloud(o.out, c, wo);
  if (!o.quiet)
    std::cerr << fmt::format("{}: {} points{} -> {}: {} points\n", o.in, n_in,
                             info.dropped_non_finite ? fmt::format(" ({} non-finite dropped)", info.dropped_non_finite)
                                                     : std::string(),
                             o.out, c.size());
}

void setup(CLI::App& app) {
  auto o = std::make_shared<Opts>();
  auto* cmd = app.add_subcommand("convert", "Convert point clouds (.pcd .ply .bin .csv .xyz .txt) or trajectories "
                                            "(.tum .kitti, BALM poses.txt in)");
  cmd->add_option("IN", o->in, "Input file")->required();
  cmd->add_option("OUT", o->out, "Output file (format from its extension)")->required();
  cmd->add_option("--encoding", o->encoding, "ascii | binary | binary_compressed (PCD) | binary_big_endian (PLY)")
      ->capture_default_str();
  cmd->add_flag("--drop-non-finite", o->drop_non_finite, "Drop NaN/Inf points instead of failing");
  cmd->add_flag("--allow-empty", o->allow_empty, "Accept and write empty clouds/trajectories");
  cmd->add_flag("--positions-only", o->positions_only, "Write x y z only");
  cmd->add_option("--voxel", o->voxel_m, "Voxel-downsample with this leaf size [m]")->check(CLI::NonNegativeNumber);
  cmd->add_option("--min-range", o->min_range_m, "Drop points closer than this [m]")->check(CLI::NonNegativeNumber);
  cmd->add_option("--max-range", o->max_range_m, "Drop points farther than this [m] (0: no limit)")
      ->check(CLI::NonNegativeNumber);
  cmd->add_option("--trajectory-format", o->trajectory_format, "tum | kitti (default: from OUT's extension, else tum)");
  cmd->add_flag("-q,--quiet", o->quiet, "No summary line on stderr");
  cmd->callback([o] { run(*o); });
}
VDBLOC_REGISTER_COMMAND("convert", setup);
}  // namespace
