// Bad sensor-model YAML (found by the bad-input audit): a typed exception naming the file and the
// problem, never std::bad_alloc or a silently ignored key.
#include <fstream>

#include "test_support.hpp"
#include "vdbloc/core/errors.hpp"
#include "vdbloc/sensor/sensor_model.hpp"

using namespace vdbloc;

namespace {
std::string writeYaml(const std::filesystem::path& dir, const std::string& name, const std::string& text) {
  const auto p = (dir / name).string();
  std::ofstream(p) << text;
  return p;
}

/// fromYaml(path) throws a vdbloc::Error whose message names `path` and contains `what`.
void expectError(const std::string& path, const std::string& what) {
  try {
    (void)SensorModel::fromYaml(path);
    ADD_FAILURE() << "no error for " << path;
  } catch (const Error& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find(path), std::string::npos) << m;
    EXPECT_NE(m.find(what), std::string::npos) << "expected '" << what << "' in: " << m;
  }
}
}  // namespace

// Old: `columns: 2000000000` passed validate() and the ray layout threw std::bad_alloc (no file
// named); a camera of 100000 x 100000 pixels likewise.
TEST(BadInputSensor, HugeRayCountIsRefused) {
  const auto dir = test::scratchDir("bad_sensor_rays");
  expectError(writeYaml(dir, "cols.yaml", "preset: vlp16\ncolumns: 2000000000\n"), "rays per scan exceeds");
  expectError(writeYaml(dir, "cam.yaml", "preset: kinect\nwidth: 100000\nheight: 100000\n"), "rays per scan exceeds");
  EXPECT_NO_THROW((void)SensorModel::fromYaml(writeYaml(dir, "ok.yaml", "preset: os0-128\ncolumns: 2048\n")));
  std::filesystem::remove_all(dir);
}

// Old: a misspelt key (`colums: 100`) was ignored and the preset's value used without a word.
TEST(BadInputSensor, UnknownKeyIsAnError) {
  const auto dir = test::scratchDir("bad_sensor_key");
  expectError(writeYaml(dir, "typo.yaml", "preset: vlp16\ncolums: 100\n"), "unknown key 'colums'");
  // every key toYaml() writes is read back
  for (const char* p : {"vlp16", "rplidar", "kinect"}) {
    const SensorModel m = SensorModel::preset(p);
    const SensorModel r = SensorModel::fromYaml(writeYaml(dir, std::string(p) + ".yaml", m.toYaml()));
    EXPECT_EQ(r.numRays(), m.numRays()) << p;
  }
  std::filesystem::remove_all(dir);
}

// Old: azimuth_min_deg: -.inf passed (inf > -inf) and every ray direction was NaN.
TEST(BadInputSensor, NonFiniteAzimuthIsRefused) {
  const auto dir = test::scratchDir("bad_sensor_az");
  expectError(writeYaml(dir, "az.yaml", "preset: vlp16\nazimuth_min_deg: -.inf\n"), "azimuth");
  std::filesystem::remove_all(dir);
}

// Old: a folder given as the sensor YAML gave "basic_filebuf::underflow error ..." from yaml-cpp.
TEST(BadInputSensor, FolderIsAnIoError) {
  const auto dir = test::scratchDir("bad_sensor_dir");
  const auto sub = (dir / "sensor.yaml").string();
  std::filesystem::create_directories(sub);
  EXPECT_THROW((void)SensorModel::fromYaml(sub), IoError);
  expectError(sub, "directory");
  std::filesystem::remove_all(dir);
}
