// A folder given where a file is expected (found by the bad-input audit): std::ifstream opens a
// folder and its first read threw "basic_filebuf::underflow error reading the file: Is a
// directory", which names no file. Each reader now throws IoError naming the path.
#include <fstream>

#include "test_support.hpp"
#include "vdbloc/core/errors.hpp"
#include "vdbloc/localization/localizer.hpp"
#include "vdbloc/mapping/octomap_io.hpp"
#include "vdbloc/twod/carmen.hpp"
#include "vdbloc/twod/occupancy_grid.hpp"

using namespace vdbloc;

namespace {
template <typename F>
void expectFolderError(F&& f, const std::string& path) {
  try {
    f();
    ADD_FAILURE() << "no error for the folder " << path;
  } catch (const IoError& e) {
    EXPECT_EQ(e.path(), path) << e.what();
    EXPECT_NE(std::string(e.what()).find("directory"), std::string::npos) << e.what();
  } catch (const std::exception& e) {
    ADD_FAILURE() << "not an IoError naming " << path << ": " << e.what();
  }
}
}  // namespace

TEST(BadInputFiles, FolderGivenAsFile) {
  const auto dir = test::scratchDir("bad_folder");
  auto folder = [&](const std::string& name) {
    const auto p = (dir / name).string();
    std::filesystem::create_directories(p);
    return p;
  };
  const auto clf = folder("log.clf"), bz = folder("log.clf.bz2"), gz = folder("log.log.gz");
  expectFolderError([&] { (void)twod::readCarmenLog(clf); }, clf);
  expectFolderError([&] { (void)twod::readCarmenLog(bz); }, bz);
  expectFolderError([&] { (void)twod::readCarmenLog(gz); }, gz);
  const auto rel = folder("aces.relations");
  expectFolderError([&] { (void)twod::readRelations(rel); }, rel);
  const auto cfg = folder("config.yaml");
  expectFolderError([&] { (void)loadLocalizerConfig(cfg); }, cfg);
  const auto bt = folder("map.bt");
  expectFolderError([&] { (void)readOctomapBinary(bt); }, bt);
  // a map_server YAML whose image is a folder
  const auto pgm = folder("map.pgm");
  const auto yaml = (dir / "map.yaml").string();
  std::ofstream(yaml) << "image: map.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.65\n"
                         "free_thresh: 0.196\n";
  expectFolderError([&] { (void)twod::OccupancyGrid::load(yaml); }, pgm);
  std::filesystem::remove_all(dir);
}
