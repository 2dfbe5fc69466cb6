// Internal voxel keys for hashing 3D points into cells (mapping, planes).
#pragma once

#include <Eigen/Core>

#include <cmath>
#include <cstdint>
#include <functional>

namespace vdbloc::detail {

struct VoxelKey {
  std::int32_t x, y, z;
  bool operator==(const VoxelKey& o) const noexcept { return x == o.x && y == o.y && z == o.z; }
};

struct VoxelKeyHash {
  std::size_t operator()(const VoxelKey& k) const noexcept {
    // Teschner et al. spatial hash primes
    return static_cast<std::size_t>((static_cast<std::uint64_t>(static_cast<std::uint32_t>(k.x)) * 73856093u) ^
                                    (static_cast<std::uint64_t>(static_cast<std::uint32_t>(k.y)) * 19349669u) ^
                                    (static_cast<std::uint64_t>(static_cast<std::uint32_t>(k.z)) * 83492791u));
  }
};

/// Cell of p for a voxel edge `inv_voxel` = 1 / edge. Caller guarantees the range fits int32.
inline VoxelKey voxelKey(const Eigen::Vector3f& p, double inv_voxel) {
  return VoxelKey{static_cast<std::int32_t>(std::floor(p.x() * inv_voxel)),
                  static_cast<std::int32_t>(std::floor(p.y() * inv_voxel)),
                  static_cast<std::int32_t>(std::floor(p.z() * inv_voxel))};
}

}  // namespace vdbloc::detail
