// Occupancy grids: map_server loading/saving, validation of corrupt files, EDT vs brute force.
#include <gtest/gtest.h>

#include <fstream>
#include <random>

#include "test_support.hpp"
#include "vdbloc/core/errors.hpp"
#include "vdbloc/twod/occupancy_grid.hpp"

using namespace vdbloc;
using namespace vdbloc::twod;
namespace fs = std::filesystem;

namespace {
void writeFile(const fs::path& p, const std::string& s) {
  std::ofstream f(p, std::ios::binary);
  f << s;
}
std::string yamlFor(const std::string& image, const std::string& extra = "") {
  return "image: " + image + "\nresolution: 0.1\norigin: [-1.0, -2.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n" + extra;
}
// 3x2 P5: top row: occ free unknown ; bottom row: free semi(128) occ
std::string tinyPgm() { return std::string("P5\n# c\n3 2\n255\n") + std::string("\x00\xfe\xcd\xfe\x80\x00", 6); }
}  // namespace

TEST(TwodMap, LoadsRealAcesMap) {
  VDBLOC_REQUIRE_DATA("carmen2d/maps/aces-corrected.yaml");
  const auto g = OccupancyGrid::load((test::dataDir() / "carmen2d/maps/aces-corrected.yaml").string());
  EXPECT_EQ(g.width(), 1378);
  EXPECT_EQ(g.height(), 1402);
  EXPECT_DOUBLE_EQ(g.resolution(), 0.05);
  EXPECT_NEAR(g.originX(), -37.401, 1e-9);
  EXPECT_EQ(g.count(CellClass::Occupied), 15921u);   // pixel value 0
  EXPECT_EQ(g.count(CellClass::Free), 378946u);      // pixel value 254
  EXPECT_EQ(g.count(CellClass::SemiOccupied), 0u);
}

TEST(TwodMap, TriStateBandAndRowOrderAndRoundTrip) {
  const auto dir = test::scratchDir("twod_map");
  writeFile(dir / "m.pgm", tinyPgm());
  writeFile(dir / "m.yaml", yamlFor("m.pgm", "semi_occupied_band: [0.45, 0.55]\n"));
  const auto g = OccupancyGrid::load((dir / "m.yaml").string());
  ASSERT_EQ(g.width(), 3);
  ASSERT_EQ(g.height(), 2);
  // PGM top row is iy = 1
  EXPECT_EQ(g.at(0, 1), CellClass::Occupied);
  EXPECT_EQ(g.at(1, 1), CellClass::Free);
  EXPECT_EQ(g.at(2, 1), CellClass::Unknown);
  EXPECT_EQ(g.at(0, 0), CellClass::Free);
  EXPECT_EQ(g.at(1, 0), CellClass::SemiOccupied);
  EXPECT_EQ(g.at(2, 0), CellClass::Occupied);
  double x, y;
  g.cellToWorld(1, 0, x, y);
  EXPECT_NEAR(x, -0.85, 1e-12);
  EXPECT_NEAR(y, -1.95, 1e-12);
  EXPECT_EQ(g.classAt(x, y), CellClass::SemiOccupied);
  // without the band, 128 is unknown (plain map_server semantics)
  writeFile(dir / "plain.yaml", yamlFor("m.pgm"));
  EXPECT_EQ(OccupancyGrid::load((dir / "plain.yaml").string()).at(1, 0), CellClass::Unknown);
  // round trip
  g.save((dir / "out.yaml").string());
  EXPECT_TRUE(fs::exists(dir / "out.pgm"));
  const auto h = OccupancyGrid::load((dir / "out.yaml").string());
  EXPECT_EQ(h.cells(), g.cells());
  EXPECT_DOUBLE_EQ(h.originY(), g.originY());
  for (const auto& e : fs::directory_iterator(dir)) EXPECT_EQ(e.path().string().find(".tmp"), std::string::npos);
}

TEST(TwodMap, SemiMaskAsciiP2AndNegate) {
  const auto dir = test::scratchDir("twod_mask");
  writeFile(dir / "a.pgm", "P2\n3 2\n15\n0 15 15\n15 15 0\n");  // negate 1: 15 = occupied
  writeFile(dir / "mask.pgm", "P2\n3 2\n1\n0 0 1\n0 0 0\n");
  writeFile(dir / "a.yaml", "image: a.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nnegate: 1\noccupied_thresh: 0.65\n"
                            "free_thresh: 0.196\nsemi_occupied_image: mask.pgm\n");
  const auto g = OccupancyGrid::load((dir / "a.yaml").string());
  EXPECT_EQ(g.at(0, 1), CellClass::Free);
  EXPECT_EQ(g.at(1, 1), CellClass::Occupied);
  EXPECT_EQ(g.at(2, 1), CellClass::SemiOccupied);  // mask overrides
  EXPECT_EQ(g.at(2, 0), CellClass::Free);
}

TEST(TwodMap, CorruptFilesThrowNamingFileAndProblem) {
  const auto dir = test::scratchDir("twod_corrupt");
  auto expectIo = [&](const std::string& yaml, const std::string& pgm, const std::string& needle) {
    writeFile(dir / "c.pgm", pgm);
    writeFile(dir / "c.yaml", yaml);
    try {
      OccupancyGrid::load((dir / "c.yaml").string());
      ADD_FAILURE() << "no exception for " << needle;
    } catch (const IoError& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find(dir.string()), std::string::npos) << e.what();
    }
  };
  expectIo(yamlFor("c.pgm"), "P5\n3 2\n255\n\x00\x01", "truncated PGM");
  expectIo(yamlFor("c.pgm"), "P6\n3 2\n255\n......", "not a PGM");
  expectIo(yamlFor("c.pgm"), "P5\n3 x\n255\n......", "malformed PGM header");
  expectIo(yamlFor("c.pgm"), "P5\n3 2\n0\n......", "maxval");
  expectIo(yamlFor("c.pgm"), "P2\n2 1\n10\n3 11\n", "exceeds maxval");
  expectIo(yamlFor("c.pgm"), "P2\n2 2\n10\n3 1\n", "truncated PGM (P2)");
  expectIo(yamlFor("missing.pgm"), tinyPgm(), "cannot open PGM");
  expectIo("image: c.pgm\norigin: [0,0,0]\noccupied_thresh: 0.65\nfree_thresh: 0.2\n", tinyPgm(), "missing key 'resolution'");
  expectIo(yamlFor("c.pgm", "bogus: 1\n"), tinyPgm(), "unknown key 'bogus'");
  expectIo("image: c.pgm\nresolution: -1\norigin: [0,0,0]\noccupied_thresh: 0.65\nfree_thresh: 0.2\n", tinyPgm(), "resolution must be in (0, 1000] m");
  // resolution 1e30 / origin 1e300 passed; AMCL then overflowed its integer cell and bin indices (UBSan)
  expectIo("image: c.pgm\nresolution: 1e30\norigin: [0,0,0]\noccupied_thresh: 0.65\nfree_thresh: 0.2\n", tinyPgm(), "resolution must be in (0, 1000] m");
  expectIo("image: c.pgm\nresolution: 0.1\norigin: [1e300,0,0]\noccupied_thresh: 0.65\nfree_thresh: 0.2\n", tinyPgm(), "within 1e9 m");
  expectIo("image: c.pgm\nresolution: 0.1\norigin: [0,0]\noccupied_thresh: 0.65\nfree_thresh: 0.2\n", tinyPgm(), "origin");
  expectIo("image: c.pgm\nresolution: 0.1\norigin: [0,0,0]\noccupied_thresh: 0.1\nfree_thresh: 0.2\n", tinyPgm(), "free_thresh must be below");
  expectIo("image: c.pgm\nresolution: 0.1\norigin: [0,0,0]\noccupied_thresh: 0.65\nfree_thresh: 0.2\nnegate: 3\n", tinyPgm(), "negate");
  expectIo(yamlFor("c.pgm", "semi_occupied_band: [0.1, 0.5]\n"), tinyPgm(), "semi_occupied_band");
  expectIo("image: [c.pgm\n", tinyPgm(), "cannot parse");
  writeFile(dir / "small.pgm", "P2\n1 1\n1\n0\n");
  expectIo(yamlFor("c.pgm", "semi_occupied_image: small.pgm\n"), tinyPgm(), "differs from the map image");
}

TEST(TwodMap, ExactEdtMatchesBruteForce) {
  std::mt19937 rng(3);
  for (int trial = 0; trial < 4; ++trial) {
    const int W = 37 + trial * 11, H = 23 + trial * 7;
    std::vector<std::uint8_t> seed(static_cast<std::size_t>(W * H), 0);
    std::bernoulli_distribution b(trial == 3 ? 0.002 : 0.03);
    for (auto& s : seed) s = b(rng);
    seed[5] = 1;
    const auto d = squaredDistanceTransform(seed, W, H);
    for (int y = 0; y < H; ++y)
      for (int x = 0; x < W; ++x) {
        float best = std::numeric_limits<float>::infinity();
        for (int v = 0; v < H; ++v)
          for (int u = 0; u < W; ++u)
            if (seed[static_cast<std::size_t>(v * W + u)]) best = std::min(best, static_cast<float>((u - x) * (u - x) + (v - y) * (v - y)));
        ASSERT_EQ(d[static_cast<std::size_t>(y * W + x)], best) << "trial " << trial << " at " << x << "," << y;
      }
  }
  // no seeds at all: infinity everywhere
  const auto e = squaredDistanceTransform(std::vector<std::uint8_t>(12, 0), 4, 3);
  for (float v : e) EXPECT_TRUE(std::isinf(v));
  EXPECT_THROW(squaredDistanceTransform(std::vector<std::uint8_t>(5, 0), 4, 3), InvalidInput);
}

TEST(TwodMap, LikelihoodFieldAndRaycast) {
  OccupancyGrid g(100, 60, 0.05, 0.0, 0.0, CellClass::Free);
  for (int iy = 0; iy < 60; ++iy) g.set(80, iy, CellClass::Occupied);  // wall at x in [4.0, 4.05)
  for (int iy = 0; iy < 60; ++iy) g.set(40, iy, CellClass::SemiOccupied);
  const LikelihoodField lf(g, 2.0);
  EXPECT_NEAR(lf.distance(3.025, 1.0), 1.0, 1e-5);   // cell centre 3.025 vs wall centre 4.025
  EXPECT_NEAR(lf.distance(0.025, 1.0), 2.0, 1e-5);   // clamped
  EXPECT_NEAR(lf.semiDistance(2.525, 1.0), 0.5, 1e-5);
  EXPECT_NEAR(lf.distance(-5, -5), 2.0, 1e-6);       // outside
  CellClass hit;
  EXPECT_NEAR(g.castRay(1.0, 1.5, 0.0, 10.0, true, hit), 1.0, 0.051);
  EXPECT_EQ(hit, CellClass::SemiOccupied);
  EXPECT_NEAR(g.castRay(1.0, 1.5, 0.0, 10.0, false, hit), 3.0, 0.051);
  EXPECT_EQ(hit, CellClass::Occupied);
  EXPECT_NEAR(g.castRay(1.0, 1.5, M_PI, 10.0, false, hit), 10.0, 1e-6);  // leaves the map
  EXPECT_NEAR(g.castRay(3.0, 0.5, M_PI / 3, 10.0, false, hit), 1.0 / std::cos(M_PI / 3), 0.11);
}
