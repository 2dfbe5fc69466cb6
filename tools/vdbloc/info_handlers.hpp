// Extension point of `vdbloc info`: a subcommand file (or any tools/vdbloc/*.cpp) registers a
// handler for a file extension without editing cmd_info.cpp:
//
//   static bool nvdbInfo(const std::string& path, bool json) { ...print...; return true; }
//   VDBLOC_REGISTER_INFO_HANDLER(".nvdb", nvdbInfo);
//
// `vdbloc info FILE` tries the handlers registered for FILE's extension (lower-case, with the
// dot) in registration order; the first that returns true has handled it. Then the built-in
// point-cloud and trajectory handlers run. A handler prints to stdout (one JSON object when
// `json`), and throws vdbloc::Error (e.g. IoError) for bad input: main() prints one line, exit 1.
#pragma once

#include <algorithm>
#include <cctype>
#include <functional>
#include <string>
#include <utility>
#include <vector>

namespace vdbloc::cli {

/// (path, json) -> handled.
using InfoHandler = std::function<bool(const std::string& path, bool json)>;

/// All registered handlers: (extension, handler). Inline function-local static: one registry per
/// program, safe to use from static initialisers in any translation unit.
inline std::vector<std::pair<std::string, InfoHandler>>& infoHandlers() {
  static std::vector<std::pair<std::string, InfoHandler>> r;
  return r;
}

/// Registers `fn` for files ending in `extension` (".nvdb"; case-insensitive).
inline void registerInfoHandler(std::string extension, InfoHandler fn) {
  std::transform(extension.begin(), extension.end(), extension.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  if (!extension.empty() && extension.front() != '.') extension.insert(extension.begin(), '.');
  infoHandlers().emplace_back(std::move(extension), std::move(fn));
}

struct InfoHandlerRegistrar {
  InfoHandlerRegistrar(const std::string& extension, InfoHandler fn) { registerInfoHandler(extension, std::move(fn)); }
};

}  // namespace vdbloc::cli

#define VDBLOC_INFO_CONCAT_(a, b) a##b
#define VDBLOC_INFO_CONCAT(a, b) VDBLOC_INFO_CONCAT_(a, b)
#define VDBLOC_REGISTER_INFO_HANDLER(ext, fn) \
  static ::vdbloc::cli::InfoHandlerRegistrar VDBLOC_INFO_CONCAT(vdbloc_info_handler_, __LINE__)(ext, fn)
