/// @file octomap_io.hpp
/// @brief Reader for binary OctoMap files (.bt, OcTree): the occupied leaves as a point cloud.
///
/// Format (OctoMap's documented binary stream): text header lines "# Octomap OcTree binary file",
/// optional "#" comments, "id OcTree", "size N", "res R", "data", then the tree depth-first: per
/// inner node two bytes holding 2 bits per child (children 0-3, then 4-7; of child i's bit pair
/// (2i, 2i+1) only the low bit = free leaf, only the high bit = occupied leaf, both = inner node
/// whose stream follows, none = no child), the children of
/// inner nodes following in child order. Tree depth 16, key 32768 at the origin; child i offsets
/// x by bit 0, y by bit 1, z by bit 2.
#pragma once

#include <cstddef>
#include <string>

#include "vdbloc/core/point_cloud.hpp"

namespace vdbloc {

/// What the reader found.
struct OctomapInfo {
  double resolution_m = 0.0;      ///< leaf edge at depth 16
  std::size_t header_size = 0;    ///< "size" from the header (nodes)
  std::size_t nodes_read = 0;     ///< nodes in the stream
  std::size_t occupied_leaves = 0;///< occupied leaves (any depth)
  std::size_t free_leaves = 0;
};

/// Reads the occupied leaves of a .bt file. Each occupied leaf becomes its centre point; with
/// `expand_pruned`, a pruned leaf above depth 16 becomes all its finest voxel centres instead.
/// Throws IoError (naming the file) for a missing file, a wrong header or a truncated stream.
PointCloud readOctomapBinary(const std::string& path, bool expand_pruned = true, OctomapInfo* info = nullptr);

}  // namespace vdbloc

namespace vdbloc {
/// Reads a map cloud by extension: .bt (OctoMap, occupied leaves) or any point-cloud format of
/// vdbloc/io (non-finite points dropped). Throws IoError.
PointCloud readMapCloud(const std::string& path);
}  // namespace vdbloc
