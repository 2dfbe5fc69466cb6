#include "vdbloc/fusion/depth_camera.hpp"

#include <nlohmann/json.hpp>
#include <png.h>
#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <cmath>
#include <csetjmp>
#include <cstdio>
#include <fstream>
#include <memory>
#include <sstream>

#include "vdbloc/core/errors.hpp"

namespace vdbloc {

void CameraIntrinsics::validate() const {
  if (width <= 0 || height <= 0) throw InvalidInput("CameraIntrinsics: width and height must be > 0");
  if (!(fx > 0) || !(fy > 0) || !std::isfinite(fx) || !std::isfinite(fy)) throw InvalidInput("CameraIntrinsics: fx, fy must be > 0");
  if (!std::isfinite(cx) || !std::isfinite(cy)) throw InvalidInput("CameraIntrinsics: cx, cy must be finite");
}

CameraIntrinsics CameraIntrinsics::tumFreiburg1() {
  CameraIntrinsics k;
  k.fx = 517.3;
  k.fy = 516.5;
  k.cx = 318.6;
  k.cy = 255.3;
  return k;
}

CameraIntrinsics CameraIntrinsics::fromFile(const std::string& path) {
  std::ifstream f(path);
  if (!f) throw IoError(path, "cannot open intrinsics file");
  std::stringstream ss;
  ss << f.rdbuf();
  const std::string text = ss.str();
  CameraIntrinsics k;
  const bool json = path.size() >= 5 && path.substr(path.size() - 5) == ".json";
  try {
    if (json) {
      const auto j = nlohmann::json::parse(text);
      if (!j.is_object()) throw ConfigError(path + ": intrinsics must be a JSON object");
      for (auto it = j.begin(); it != j.end(); ++it) {
        static const char* known[] = {"width", "height", "intrinsic_matrix", "fx", "fy", "cx", "cy"};
        if (std::find_if(std::begin(known), std::end(known), [&](const char* n) { return it.key() == n; }) == std::end(known))
          throw ConfigError(path + ": unknown key '" + it.key() + "'");
      }
      if (j.contains("width")) k.width = j.at("width").get<int>();
      if (j.contains("height")) k.height = j.at("height").get<int>();
      if (j.contains("intrinsic_matrix")) {
        const auto m = j.at("intrinsic_matrix").get<std::vector<double>>();
        if (m.size() != 9) throw ConfigError(path + ": key 'intrinsic_matrix' needs 9 numbers");
        // Open3D stores the 3x3 matrix column-major: [fx 0 0, 0 fy 0, cx cy 1]
        k.fx = m[0];
        k.fy = m[4];
        k.cx = m[6];
        k.cy = m[7];
      }
      for (const char* n : {"fx", "fy", "cx", "cy"})
        if (j.contains(n)) (std::string(n) == "fx" ? k.fx : std::string(n) == "fy" ? k.fy : std::string(n) == "cx" ? k.cx : k.cy) = j.at(n).get<double>();
    } else {
      const YAML::Node y = YAML::Load(text);
      if (!y.IsMap()) throw ConfigError(path + ": intrinsics must be a map");
      for (const auto& kv : y) {
        const std::string key = kv.first.as<std::string>();
        if (key == "width") k.width = kv.second.as<int>();
        else if (key == "height") k.height = kv.second.as<int>();
        else if (key == "fx") k.fx = kv.second.as<double>();
        else if (key == "fy") k.fy = kv.second.as<double>();
        else if (key == "cx") k.cx = kv.second.as<double>();
        else if (key == "cy") k.cy = kv.second.as<double>();
        else throw ConfigError(path + ": unknown key '" + key + "'");
      }
    }
  } catch (const nlohmann::json::exception& e) {
    throw ConfigError(path + ": bad intrinsics JSON: " + e.what());
  } catch (const YAML::Exception& e) {
    throw ConfigError(path + ": bad intrinsics YAML: " + e.what());
  }
  try {
    k.validate();
  } catch (const InvalidInput& e) {
    throw ConfigError(path + ": " + e.what());
  }
  return k;
}

namespace {
struct PngErr {
  std::jmp_buf jb;
  char msg[256] = {0};
};
void pngError(png_structp p, png_const_charp m) {
  auto* e = static_cast<PngErr*>(png_get_error_ptr(p));
  std::snprintf(e->msg, sizeof(e->msg), "%s", m);
  std::longjmp(e->jb, 1);
}
void pngWarn(png_structp, png_const_charp) {}
}  // namespace

DepthImage readDepthPng(const std::string& path) {
  std::FILE* fp = std::fopen(path.c_str(), "rb");
  if (!fp) throw IoError(path, "cannot open");
  std::unique_ptr<std::FILE, int (*)(std::FILE*)> guard(fp, &std::fclose);
  unsigned char sig[8];
  if (std::fread(sig, 1, 8, fp) != 8 || png_sig_cmp(sig, 0, 8) != 0) throw IoError(path, "not a PNG file");
  PngErr err;
  png_structp png = png_create_read_struct(PNG_LIBPNG_VER_STRING, &err, pngError, pngWarn);
  if (!png) throw IoError(path, "libpng: out of memory");
  png_infop info = png_create_info_struct(png);
  DepthImage img;
  std::vector<png_bytep> rows;
  std::string problem;
  if (setjmp(err.jb)) {
    png_destroy_read_struct(&png, &info, nullptr);
    throw IoError(path, std::string("corrupt PNG: ") + err.msg);
  }
  png_init_io(png, fp);
  png_set_sig_bytes(png, 8);
  png_read_info(png, info);
  const png_uint_32 w = png_get_image_width(png, info), h = png_get_image_height(png, info);
  const int depth = png_get_bit_depth(png, info), ctype = png_get_color_type(png, info);
  if (depth != 16 || ctype != PNG_COLOR_TYPE_GRAY) {
    problem = "expected a 16-bit grayscale depth PNG, got bit depth " + std::to_string(depth) + ", colour type " + std::to_string(ctype);
  } else if (w == 0 || h == 0 || w > 65536 || h > 65536) {
    problem = "bad image size";
  } else {
#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__
    png_set_swap(png);  // PNG stores 16-bit big-endian
#endif
    png_read_update_info(png, info);
    img.width = static_cast<int>(w);
    img.height = static_cast<int>(h);
    img.data.resize(static_cast<std::size_t>(w) * h);
    rows.resize(h);
    for (png_uint_32 y = 0; y < h; ++y) rows[y] = reinterpret_cast<png_bytep>(img.data.data() + static_cast<std::size_t>(y) * w);
    png_read_image(png, rows.data());
    png_read_end(png, nullptr);
  }
  png_destroy_read_struct(&png, &info, nullptr);
  if (!problem.empty()) throw IoError(path, problem);
  return img;
}

void writeDepthPng(const std::string& path, const DepthImage& img) {
  if (img.width <= 0 || img.height <= 0 || img.data.size() != static_cast<std::size_t>(img.width) * static_cast<std::size_t>(img.height))
    throw InvalidInput("writeDepthPng: image size and data disagree");
  const std::string tmp = path + ".tmp";
  std::FILE* fp = std::fopen(tmp.c_str(), "wb");
  if (!fp) throw IoError(path, "cannot open for writing");
  PngErr err;
  png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, &err, pngError, pngWarn);
  png_infop info = png ? png_create_info_struct(png) : nullptr;
  std::vector<png_bytep> rows(static_cast<std::size_t>(img.height));
  std::vector<std::uint16_t> copy = img.data;
  if (!png || !info || setjmp(err.jb)) {
    png_destroy_write_struct(&png, &info);
    std::fclose(fp);
    std::remove(tmp.c_str());
    throw IoError(path, std::string("PNG write failed: ") + err.msg);
  }
  png_init_io(png, fp);
  png_set_IHDR(png, info, static_cast<png_uint_32>(img.width), static_cast<png_uint_32>(img.height), 16, PNG_COLOR_TYPE_GRAY,
               PNG_INTERLACE_NONE, PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
  png_write_info(png, info);
#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__
  png_set_swap(png);
#endif
  for (int y = 0; y < img.height; ++y) rows[static_cast<std::size_t>(y)] = reinterpret_cast<png_bytep>(copy.data() + static_cast<std::size_t>(y) * img.width);
  png_write_image(png, rows.data());
  png_write_end(png, nullptr);
  png_destroy_write_struct(&png, &info);
  const bool ok = std::fflush(fp) == 0;
  std::fclose(fp);
  if (!ok || std::rename(tmp.c_str(), path.c_str()) != 0) {
    std::remove(tmp.c_str());
    throw IoError(path, "write/rename failed");
  }
}

PointCloud depthToCloud(const DepthImage& img, const CameraIntrinsics& K, const DepthToCloudSettings& s, DepthToCloudStats* stats) {
  K.validate();
  if (img.width != K.width || img.height != K.height)
    throw InvalidInput("depthToCloud: image is " + std::to_string(img.width) + "x" + std::to_string(img.height) + " but the intrinsics are for " +
                       std::to_string(K.width) + "x" + std::to_string(K.height));
  if (img.data.size() != static_cast<std::size_t>(img.width) * static_cast<std::size_t>(img.height))
    throw InvalidInput("depthToCloud: image data size differs from width * height");
  if (!(s.depth_scale > 0) || !std::isfinite(s.depth_scale)) throw InvalidInput("depthToCloud: depth_scale must be > 0");
  if (!(s.min_depth_m >= 0) || !(s.max_depth_m > s.min_depth_m)) throw InvalidInput("depthToCloud: need 0 <= min_depth_m < max_depth_m");
  if (s.stride < 1) throw InvalidInput("depthToCloud: stride must be >= 1");
  DepthToCloudStats st;
  PointCloud c;
  c.frame_id = "camera";
  c.stamp = img.stamp;
  std::vector<float> depths;
  const double inv_scale = 1.0 / s.depth_scale;
  for (int v = 0; v < img.height; v += s.stride)
    for (int u = 0; u < img.width; u += s.stride) {
      ++st.pixels;
      const std::uint16_t raw = img.at(u, v);
      if (raw == 0) {
        ++st.no_return;
        continue;
      }
      const double z = raw * inv_scale;
      if (z < s.min_depth_m) {
        ++st.too_near;
        continue;
      }
      if (z > s.max_depth_m) {
        ++st.too_far;
        continue;
      }
      c.push_back(Eigen::Vector3f(static_cast<float>((u - K.cx) * z / K.fx), static_cast<float>((v - K.cy) * z / K.fy), static_cast<float>(z)));
      depths.push_back(static_cast<float>(z));
    }
  st.valid = c.size();
  if (!depths.empty()) {
    const auto mm = std::minmax_element(depths.begin(), depths.end());
    st.min_depth_m = *mm.first;
    st.max_depth_m = *mm.second;
    std::nth_element(depths.begin(), depths.begin() + static_cast<std::ptrdiff_t>(depths.size() / 2), depths.end());
    st.median_depth_m = depths[depths.size() / 2];
  }
  if (stats) *stats = st;
  return c;
}

}  // namespace vdbloc
