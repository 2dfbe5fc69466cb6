// A downstream project: find_package(vdbloc) + vdbloc::vdbloc, transform a cloud, print one number.
#include <vdbloc/core/transform.hpp>

#include <cstdio>

int main() {
  vdbloc::PointCloud c;
  c.push_back({1.f, 2.f, 3.f});
  const auto out = vdbloc::transformCloud(c, vdbloc::poseFromXYZRPY(1, 0, 0, 0, 0, 0));
  std::printf("%.1f\n", out.points[0].x());
  return out.points[0].x() == 2.f ? 0 : 1;
}
