/// @file atomic_file.hpp
/// @brief Atomic file writes: write a temporary file in the target's folder, then rename it.
/// A failure (exception in the writer, disk full) removes the temporary and leaves any existing
/// target untouched, so readers never see partial output.
#pragma once

#include <functional>
#include <ostream>
#include <string>

namespace vdbloc {

/// Calls `write(stream)` on a binary stream to a temporary file next to `path`, checks the stream,
/// then renames it to `path`. @throws IoError naming `path`; rethrows what `write` throws.
void writeFileAtomic(const std::string& path, const std::function<void(std::ostream&)>& write);
/// Writes `bytes` atomically.
void writeFileAtomic(const std::string& path, const std::string& bytes);

}  // namespace vdbloc
