#include "vdbloc/sensor/sensor_model.hpp"

#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "io/io_util.hpp"
#include "vdbloc/core/errors.hpp"

namespace vdbloc {

namespace {
constexpr float kPi = 3.14159265358979323846f;
constexpr float deg(float d) { return d * kPi / 180.f; }

SensorModel spinning(const std::string& name, std::vector<float> elev_deg, int cols, float rmin, float rmax,
                     float sigma, float rate) {
  SensorModel m;
  m.name = name;
  m.kind = SensorKind::SpinningLidar;
  for (float e : elev_deg) m.elevations_rad.push_back(deg(e));
  m.columns = cols;
  m.azimuth_min_rad = -kPi;
  m.azimuth_max_rad = kPi;
  m.min_range_m = rmin;
  m.max_range_m = rmax;
  m.range_noise_sigma_m = sigma;
  m.dropout_prob = 0.01f;
  m.rate_hz = rate;
  return m;
}

std::vector<float> uniform(float lo, float hi, int n) {
  std::vector<float> v(n);
  for (int i = 0; i < n; ++i) v[i] = n == 1 ? lo : lo + (hi - lo) * static_cast<float>(i) / static_cast<float>(n - 1);
  return v;
}
}  // namespace

float SensorModel::azimuth(int column) const noexcept {
  const int n = std::max(columns, 1);
  if (kind == SensorKind::SpinningLidar)
    return azimuth_min_rad + (azimuth_max_rad - azimuth_min_rad) * static_cast<float>(column) / static_cast<float>(n);
  // planar: both ends inclusive (e.g. -135 .. +135 deg in 1081 steps)
  return n == 1 ? azimuth_min_rad
                : azimuth_min_rad + (azimuth_max_rad - azimuth_min_rad) * static_cast<float>(column) / static_cast<float>(n - 1);
}

Eigen::Vector3f SensorModel::direction(std::size_t i) const {
  if (kind == SensorKind::DepthCamera) {
    const std::size_t u = i % static_cast<std::size_t>(width), v = i / static_cast<std::size_t>(width);
    Eigen::Vector3f d((static_cast<float>(u) - cx) / fx, (static_cast<float>(v) - cy) / fy, 1.f);
    return d.normalized();
  }
  const std::size_t c = i % static_cast<std::size_t>(columns), b = i / static_cast<std::size_t>(columns);
  const float az = azimuth(static_cast<int>(c)), el = elevations_rad[b];
  return Eigen::Vector3f(std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el));
}

std::vector<Eigen::Vector3f> SensorModel::directions() const {
  std::vector<Eigen::Vector3f> d(numRays());
  for (std::size_t i = 0; i < d.size(); ++i) d[i] = direction(i);
  return d;
}

void SensorModel::validate() const {
  auto bad = [&](const std::string& what) { throw InvalidInput("sensor model '" + name + "': " + what); };
  if (!(min_range_m >= 0.f) || !(max_range_m > min_range_m) || !std::isfinite(max_range_m))
    bad("need 0 <= min_range_m < max_range_m (finite), got " + std::to_string(min_range_m) + " .. " + std::to_string(max_range_m));
  if (!(range_noise_sigma_m >= 0.f)) bad("range_noise_sigma_m must be >= 0");
  if (!(dropout_prob >= 0.f && dropout_prob <= 1.f)) bad("dropout_prob must be in [0, 1]");
  if (kind == SensorKind::DepthCamera) {
    if (width <= 0 || height <= 0) bad("camera needs width, height > 0");
    if (!(fx > 0.f) || !(fy > 0.f)) bad("camera needs fx, fy > 0");
  } else {
    if (elevations_rad.empty()) bad("no beams (elevations)");
    if (columns <= 0) bad("columns must be > 0");
    for (float e : elevations_rad)
      if (!std::isfinite(e) || std::abs(e) > kPi / 2) bad("beam elevation out of [-90, 90] deg");
    if (!std::isfinite(azimuth_min_rad) || !std::isfinite(azimuth_max_rad) || !(azimuth_max_rad > azimuth_min_rad))
      bad("azimuth_max must exceed azimuth_min (both finite)");
  }
  // A typo'd count (columns: 2000000000) would otherwise end in std::bad_alloc when the rays are
  // laid out; the largest presets cast about 10^5 rays per scan.
  if (numRays() > kMaxRays)
    bad(std::to_string(beams()) + " x " + std::to_string(cols()) + " rays per scan exceeds the limit of " +
        std::to_string(kMaxRays));
}

SensorModel SensorModel::preset(std::string_view n) {
  if (n == "vlp16") {
    // Velodyne VLP-16: 16 beams -15..+15 deg every 2 deg, 0.2 deg azimuth at 10 Hz (1800 columns),
    // 100 m range, +-3 cm accuracy (sigma ~ 1.5 cm).
    return spinning("vlp16", uniform(-15.f, 15.f, 16), 1800, 0.5f, 100.f, 0.015f, 10.f);
  }
  if (n == "os0-128") {
    // Ouster OS0-128: 90 deg vertical FOV (+-45), 1024 columns, 0.3-50 m (rev 6 spec ~ 50 m at 80% refl.)
    return spinning("os0-128", uniform(-45.f, 45.f, 128), 1024, 0.3f, 50.f, 0.01f, 10.f);
  }
  if (n == "os1-64") {
    // Ouster OS1-64: 45 deg vertical FOV (+-22.5), 1024 columns, up to 120 m
    return spinning("os1-64", uniform(-22.5f, 22.5f, 64), 1024, 0.3f, 120.f, 0.01f, 10.f);
  }
  if (n == "utm30lx") {
    // Hokuyo UTM-30LX: 270 deg, 0.25 deg steps (1081 beams), 0.1-30 m, +-30 mm
    SensorModel m;
    m.name = "utm30lx";
    m.kind = SensorKind::Planar2D;
    m.elevations_rad = {0.f};
    m.columns = 1081;
    m.azimuth_min_rad = deg(-135.f);
    m.azimuth_max_rad = deg(135.f);
    m.min_range_m = 0.1f;
    m.max_range_m = 30.f;
    m.range_noise_sigma_m = 0.01f;
    m.rate_hz = 40.f;
    return m;
  }
  if (n == "rplidar") {
    // Slamtec RPLidar A1/A2: 360 deg, 1 deg steps, 0.15-6 m (A1 ~ 12 m max; 6 m as in the KNN seed)
    SensorModel m;
    m.name = "rplidar";
    m.kind = SensorKind::Planar2D;
    m.elevations_rad = {0.f};
    m.columns = 360;
    m.azimuth_min_rad = 0.f;
    m.azimuth_max_rad = deg(359.f);
    m.min_range_m = 0.15f;
    m.max_range_m = 6.f;
    m.range_noise_sigma_m = 0.005f;
    m.rate_hz = 10.f;
    return m;
  }
  if (n == "kinect") {
    // Kinect v1 / PrimeSense: 640x480, fx=fy ~ 525, 0.5-4.5 m
    SensorModel m;
    m.name = "kinect";
    m.kind = SensorKind::DepthCamera;
    m.width = 640;
    m.height = 480;
    m.fx = 525.f;
    m.fy = 525.f;
    m.cx = 319.5f;
    m.cy = 239.5f;
    m.min_range_m = 0.5f;
    m.max_range_m = 4.5f;
    m.range_noise_sigma_m = 0.005f;
    m.rate_hz = 30.f;
    return m;
  }
  throw InvalidInput("unknown sensor preset '" + std::string(n) + "' (known: vlp16, os0-128, os1-64, utm30lx, rplidar, kinect)");
}

std::vector<std::string> SensorModel::presetNames() { return {"vlp16", "os0-128", "os1-64", "utm30lx", "rplidar", "kinect"}; }

SensorModel SensorModel::fromYaml(const std::string& path) {
  io_detail::rejectDirectory(path, "a sensor YAML file");
  std::ifstream f(path);
  if (!f) throw IoError(path, "cannot open sensor YAML");
  std::stringstream ss;
  ss << f.rdbuf();
  return fromYamlText(ss.str(), path);
}

SensorModel SensorModel::fromYamlText(const std::string& text, const std::string& path) {
  YAML::Node y;
  try {
    y = YAML::Load(text);
  } catch (const std::exception& e) {
    throw ConfigError(path + ": cannot parse sensor YAML: " + e.what());
  }
  try {
    static const char* const kKeys[] = {"preset", "name", "kind", "elevations_deg", "columns", "azimuth_min_deg",
                                        "azimuth_max_deg", "width", "height", "fx", "fy", "cx", "cy", "min_range_m",
                                        "max_range_m", "range_noise_sigma_m", "dropout_prob", "rate_hz"};
    if (y.IsMap())
      for (const auto& kv : y) {
        const std::string k = kv.first.as<std::string>();
        if (std::find(std::begin(kKeys), std::end(kKeys), k) == std::end(kKeys))
          throw ConfigError(path + ": unknown key '" + k + "' in sensor YAML");
      }
    SensorModel m;
    if (y["preset"]) m = preset(y["preset"].as<std::string>());
    if (y["name"]) m.name = y["name"].as<std::string>();
    if (m.name.empty()) m.name = std::filesystem::path(path).stem().string();
    if (y["kind"]) {
      const auto k = y["kind"].as<std::string>();
      if (k == "spinning") m.kind = SensorKind::SpinningLidar;
      else if (k == "planar") m.kind = SensorKind::Planar2D;
      else if (k == "camera") m.kind = SensorKind::DepthCamera;
      else throw ConfigError(path + ": key 'kind' must be spinning, planar or camera, got '" + k + "'");
    }
    if (y["elevations_deg"]) {
      m.elevations_rad.clear();
      for (const auto& e : y["elevations_deg"]) m.elevations_rad.push_back(deg(e.as<float>()));
    }
    auto getf = [&](const char* key, float& v) { if (y[key]) v = y[key].as<float>(); };
    auto geti = [&](const char* key, int& v) { if (y[key]) v = y[key].as<int>(); };
    geti("columns", m.columns);
    if (y["azimuth_min_deg"]) m.azimuth_min_rad = deg(y["azimuth_min_deg"].as<float>());
    if (y["azimuth_max_deg"]) m.azimuth_max_rad = deg(y["azimuth_max_deg"].as<float>());
    geti("width", m.width);
    geti("height", m.height);
    getf("fx", m.fx);
    getf("fy", m.fy);
    getf("cx", m.cx);
    getf("cy", m.cy);
    getf("min_range_m", m.min_range_m);
    getf("max_range_m", m.max_range_m);
    getf("range_noise_sigma_m", m.range_noise_sigma_m);
    getf("dropout_prob", m.dropout_prob);
    getf("rate_hz", m.rate_hz);
    m.validate();
    return m;
  } catch (const YAML::Exception& e) {
    throw ConfigError(path + ": bad value in sensor YAML: " + e.what());
  } catch (const InvalidInput& e) {
    throw ConfigError(path + ": " + e.what());
  }
}

SensorModel SensorModel::fromNameOrFile(const std::string& s) {
  if (std::filesystem::exists(s)) return fromYaml(s);
  return preset(s);
}

std::string SensorModel::toYaml() const {
  std::ostringstream os;
  os.precision(9);
  os << "name: " << name << "\n";
  os << "kind: " << (kind == SensorKind::SpinningLidar ? "spinning" : kind == SensorKind::Planar2D ? "planar" : "camera") << "\n";
  if (kind == SensorKind::DepthCamera) {
    os << "width: " << width << "\nheight: " << height << "\nfx: " << fx << "\nfy: " << fy << "\ncx: " << cx << "\ncy: " << cy << "\n";
  } else {
    os << "elevations_deg: [";
    for (std::size_t i = 0; i < elevations_rad.size(); ++i) os << (i ? ", " : "") << elevations_rad[i] * 180.f / kPi;
    os << "]\ncolumns: " << columns << "\nazimuth_min_deg: " << azimuth_min_rad * 180.f / kPi
       << "\nazimuth_max_deg: " << azimuth_max_rad * 180.f / kPi << "\n";
  }
  os << "min_range_m: " << min_range_m << "\nmax_range_m: " << max_range_m << "\nrange_noise_sigma_m: " << range_noise_sigma_m
     << "\ndropout_prob: " << dropout_prob << "\nrate_hz: " << rate_hz << "\n";
  return os.str();
}

}  // namespace vdbloc
