/// @file point_cloud_io.hpp
/// @brief Reading and writing point clouds: PCD (ascii, binary, binary_compressed), PLY (ascii,
/// binary little/big endian), KITTI .bin (float32 x y z i) and text (.csv, .xyz, .txt).
///
/// Every reader validates what it reads and throws IoError("<path>: <problem>") for malformed,
/// truncated or inconsistent files, never crashes and never returns a partial cloud. By default
/// non-finite points (NaN/Inf) and empty clouds are errors too (see ReadOptions). Writers write a
/// temporary file in the same folder and rename it over the target, so a failed write leaves no
/// partial file behind. Details and the exact validation rules: docs/io.md.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "vdbloc/core/point_cloud.hpp"

namespace vdbloc {

/// File formats known to the point-cloud reader/writer.
enum class CloudFormat { Auto, Pcd, Ply, KittiBin, Text };

/// Encodings (PCD: ascii/binary/binary_compressed; PLY: ascii/binary_little_endian/binary_big_endian).
enum class CloudEncoding { Default, Ascii, Binary, BinaryCompressed, BinaryBigEndian };

const char* toString(CloudFormat f) noexcept;
const char* toString(CloudEncoding e) noexcept;

/// What readPointCloud does with points whose x, y or z is NaN or infinite.
enum class NonFinitePolicy {
  Error,  ///< throw IoError naming the file and the index of the first bad point (default)
  Drop,   ///< drop those points (attributes follow); the count is reported in CloudFileInfo
  Keep,   ///< keep them as read (e.g. organized PCD clouds); downstream code must cope
};

/// Options of readPointCloud.
struct ReadOptions {
  CloudFormat format = CloudFormat::Auto;          ///< Auto: by extension (.pcd .ply .bin .csv .xyz .txt)
  NonFinitePolicy non_finite = NonFinitePolicy::Error;  ///< NaN/Inf point handling
  bool allow_empty = false;                        ///< false: a cloud with 0 points is an error
  bool read_attributes = true;                     ///< false: positions only (faster, less memory)
};

/// One field/property as declared in the file header.
struct CloudFieldInfo {
  std::string name;   ///< as in the file, e.g. "x", "intensity", "scalar_intensity"
  char type = 'F';    ///< 'F' float, 'I' signed int, 'U' unsigned int
  int size = 4;       ///< bytes per element
  int count = 1;      ///< elements per point
};

/// What a file declared and what the reader did with it (filled by readPointCloud on success).
struct CloudFileInfo {
  CloudFormat format = CloudFormat::Auto;
  CloudEncoding encoding = CloudEncoding::Default;
  std::vector<CloudFieldInfo> fields;  ///< every field in the file, mapped or not
  std::size_t width = 0;               ///< PCD WIDTH (PLY/bin/text: number of points)
  std::size_t height = 1;              ///< PCD HEIGHT (1 for unorganized clouds)
  std::size_t points_in_file = 0;      ///< points stored in the file
  std::size_t dropped_non_finite = 0;  ///< points dropped by NonFinitePolicy::Drop
  std::string version;                 ///< PCD VERSION / PLY format version
  std::uint64_t file_bytes = 0;
};

/// Reads a point cloud. The format is chosen by extension unless options.format says otherwise.
/// Mapped attributes: intensity (PCD/PLY "intensity", "scalar_intensity", "i", "reflectance"),
/// normals ("normal_x/y/z" or "nx/ny/nz"), ring ("ring"), per-point time ("time", or "t": integer
/// "t" is taken as nanoseconds, float "t"/"time" as seconds). Other fields are listed in `info`
/// and otherwise ignored.
/// @throws IoError naming the file and the problem (missing, unknown extension, malformed header,
///         truncated data, corrupt compression, non-finite points, empty cloud).
PointCloud readPointCloud(const std::string& path, const ReadOptions& options = {},
                          CloudFileInfo* info = nullptr);

/// Reads only the header / metadata of a point-cloud file (PCD, PLY; .bin and text are scanned
/// for their point count). Validates the header the same way readPointCloud does.
CloudFileInfo inspectPointCloud(const std::string& path, CloudFormat format = CloudFormat::Auto);

/// Options of writePointCloud.
struct WriteOptions {
  CloudFormat format = CloudFormat::Auto;          ///< Auto: by extension
  CloudEncoding encoding = CloudEncoding::Default; ///< PCD default Binary; PLY default Binary (little endian)
  bool write_attributes = true;                    ///< write intensity/normals/time/ring when present
  bool allow_empty = false;                        ///< false: writing an empty cloud is an error
  bool allow_non_finite = false;                   ///< false: a NaN/Inf point is an error
};

/// Writes a point cloud (temporary file in the same folder, then rename).
/// .pcd: fields x y z [intensity] [normal_x normal_y normal_z] [time] [ring]; .ply: vertex x y z
/// [intensity] [nx ny nz] [time] [ring]; .bin: x y z intensity (0 when absent); .xyz/.txt: space
/// separated x y z [intensity], with a header line naming the columns only when normals/time/ring
/// are written too; .csv: always a header line, then comma-separated values.
/// @throws IoError (cannot write, unknown extension, bad encoding for the format) or InvalidInput
///         (inconsistent cloud, empty or non-finite unless allowed).
void writePointCloud(const std::string& path, const PointCloud& cloud, const WriteOptions& options = {});

/// Format implied by a file name's extension (case-insensitive); CloudFormat::Auto if unknown.
CloudFormat cloudFormatFromPath(const std::string& path) noexcept;

}  // namespace vdbloc
