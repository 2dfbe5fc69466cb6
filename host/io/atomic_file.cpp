#include "vdbloc/io/atomic_file.hpp"

#include <unistd.h>

#include <atomic>
#include <cstdio>
#include <filesystem>
#include <fstream>

#include "vdbloc/core/errors.hpp"

namespace vdbloc {

void writeFileAtomic(const std::string& path, const std::function<void(std::ostream&)>& write) {
  namespace fs = std::filesystem;
  static std::atomic<unsigned> counter{0};
  if (path.empty()) throw IoError(path, "empty output path");
  std::error_code ec;
  if (fs::is_directory(path, ec)) throw IoError(path, "is a directory");
  const fs::path target(path);
  const fs::path dir = target.has_parent_path() ? target.parent_path() : fs::path(".");
  if (!fs::is_directory(dir, ec)) throw IoError(path, "folder " + dir.string() + " does not exist");
  // Same folder as the target so that rename() is atomic (same file system).
  const fs::path tmp = dir / ("." + target.filename().string() + ".tmp." + std::to_string(::getpid()) + "." +
                              std::to_string(counter.fetch_add(1)));
  try {
    std::ofstream f(tmp, std::ios::binary | std::ios::trunc);
    if (!f) throw IoError(path, "cannot open a temporary file in " + dir.string() + " for writing");
    write(f);
    f.flush();
    if (!f) throw IoError(path, "write failed (disk full?)");
    f.close();
    if (f.fail()) throw IoError(path, "closing the temporary file failed");
  } catch (...) {
    fs::remove(tmp, ec);
    throw;
  }
  fs::rename(tmp, target, ec);
  if (ec) {
    std::error_code ec2;
    fs::remove(tmp, ec2);
    throw IoError(path, "rename of the temporary file failed: " + ec.message());
  }
}

void writeFileAtomic(const std::string& path, const std::string& bytes) {
  writeFileAtomic(path, [&](std::ostream& os) { os.write(bytes.data(), static_cast<std::streamsize>(bytes.size())); });
}

}  // namespace vdbloc
