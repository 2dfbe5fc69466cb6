// Internal: per-format readers and writers behind readPointCloud/writePointCloud.
#pragma once

#include <string>

#include "vdbloc/io/point_cloud_io.hpp"

namespace vdbloc::io_detail {

// `bytes` is the whole file. With header_only the data is validated for size only and an empty
// cloud is returned.
PointCloud readPcd(const std::string& path, const std::string& bytes, const ReadOptions& o, CloudFileInfo& info,
                   bool header_only);
PointCloud readPly(const std::string& path, const std::string& bytes, const ReadOptions& o, CloudFileInfo& info,
                   bool header_only);
PointCloud readKittiBin(const std::string& path, const std::string& bytes, const ReadOptions& o, CloudFileInfo& info,
                        bool header_only);
PointCloud readTextCloud(const std::string& path, const std::string& bytes, const ReadOptions& o, CloudFileInfo& info,
                         bool header_only);

// Return the file content; the caller writes it atomically.
std::string encodePcd(const std::string& path, const PointCloud& c, const WriteOptions& o);
std::string encodePly(const std::string& path, const PointCloud& c, const WriteOptions& o);
std::string encodeKittiBin(const std::string& path, const PointCloud& c, const WriteOptions& o);
std::string encodeTextCloud(const std::string& path, const PointCloud& c, const WriteOptions& o, bool csv);

}  // namespace vdbloc::io_detail
