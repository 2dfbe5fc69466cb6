// vdbloc amcl / vdbloc knn: output contract and error handling.
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <array>
#include <cstdio>
#include <fstream>

#include "test_support.hpp"

namespace {
struct Run {
  int rc = -1;
  std::string out;  ///< stdout followed by stderr
};
Run run(const std::string& args) {
  const auto dir = vdbloc::test::scratchDir("twod_cli_run");
  const vdbloc::test::CliRun c = vdbloc::test::runCli(args, dir);
  std::filesystem::remove_all(dir);
  return {c.rc, c.out + c.err};
}
}  // namespace

TEST(TwodCli, AmclJsonContractOnAcesSlice) {
  VDBLOC_REQUIRE_DATA("carmen2d/aces.clf.bz2");
  const auto D = vdbloc::test::dataDir() / "carmen2d";
  const auto out = vdbloc::test::scratchDir("twod_cli_amcl");
  const auto r = run("amcl --map " + (D / "maps/aces-corrected.yaml").string() + " --log " + (D / "aces.clf.bz2").string() +
                     " --relations " + (D / "aces.relations").string() + " --out " + out.string() +
                     " --max-scans 600 --json --set global_particles=20000");
  ASSERT_EQ(r.rc, 0) << r.out;
  const auto j = nlohmann::json::parse(r.out.substr(r.out.find('{')));
  for (const char* k : {"trans_err_mean_m", "trans_err_std_m", "rot_err_mean_deg", "rot_err_std_deg", "n_relations"})
    EXPECT_TRUE(j.contains(k)) << k;
  EXPECT_GT(j["n_relations"].get<int>(), 10);
  std::ifstream tum(out / "trajectory.tum");
  std::string line;
  int n = 0;
  while (std::getline(tum, line)) ++n;
  EXPECT_EQ(n, 600);
  EXPECT_TRUE(std::filesystem::exists(out / "metrics.json"));
  std::ifstream cov(out / "covariance.txt");
  int nc = 0;
  double t, cxx, cxy, cxt, cyy, cyt, ctt;
  while (cov >> t >> cxx >> cxy >> cxt >> cyy >> cyt >> ctt) {
    ++nc;
    EXPECT_GE(cxx, 0.0);
    EXPECT_GE(ctt, 0.0);
  }
  EXPECT_EQ(nc, 600);
  EXPECT_TRUE(std::filesystem::exists(out / "config.yaml"));
}

TEST(TwodCli, AmclBadInputIsOneLineAndExit1) {
  const auto dir = vdbloc::test::scratchDir("twod_cli_bad");
  std::ofstream(dir / "m.yaml") << "image: nope.pgm\nresolution: 0.05\norigin: [0,0,0]\noccupied_thresh: 0.65\nfree_thresh: 0.2\n";
  std::ofstream(dir / "l.clf") << "FLASER 2 1 1 0 0 0 0 0 0 1 h 1\n";
  const auto r = run("amcl --map " + (dir / "m.yaml").string() + " --log " + (dir / "l.clf").string() + " --out " + (dir / "o").string());
  EXPECT_EQ(r.rc, 1);
  EXPECT_NE(r.out.find("nope.pgm"), std::string::npos) << r.out;
  EXPECT_EQ(std::count(r.out.begin(), r.out.end(), '\n'), 1) << r.out;
  const auto r2 = run("amcl --map m.yaml --log l.clf --out o --set bogus=1");
  EXPECT_EQ(r2.rc, 1);
  EXPECT_NE(r2.out.find("bogus"), std::string::npos) << r2.out;
}

TEST(TwodCli, KnnRoomJson) {
  const auto r = run("knn room --nodes 3 --ref-scans 4 --tests 2 --json");
  ASSERT_EQ(r.rc, 0) << r.out;
  const auto j = nlohmann::json::parse(r.out.substr(r.out.find('{')));
  ASSERT_TRUE(j.contains("tables"));
  EXPECT_EQ(j["tables"].size(), 9u);
  EXPECT_TRUE(j["tables"][0]["within_refined"].contains("4cm"));
  EXPECT_EQ(j["nodes"].get<int>(), 3);
}
