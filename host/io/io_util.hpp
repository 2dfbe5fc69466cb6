// Internal helpers shared by the readers/writers in host/io (not installed).
#pragma once

#include <algorithm>
#include <cctype>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <string>
#include <string_view>
#include <system_error>
#include <vector>

#include "vdbloc/core/errors.hpp"

namespace vdbloc::io_detail {

/// IoError "is a directory, not KIND" when path names a folder (an ifstream opens one without
/// error and then reads nothing, or a bogus size). Readers call it before they open the file.
inline void rejectDirectory(const std::string& path, const char* kind = "a file") {
  std::error_code ec;
  if (std::filesystem::is_directory(path, ec)) throw IoError(path, std::string("is a directory, not ") + kind);
}

/// Reads a whole file; IoError for missing files, folders and read failures.
inline std::string readFileBytes(const std::string& path) {
  std::error_code ec;
  if (!std::filesystem::exists(path, ec)) throw IoError(path, "no such file");
  rejectDirectory(path);
  std::ifstream f(path, std::ios::binary);
  if (!f) throw IoError(path, "cannot open for reading");
  f.seekg(0, std::ios::end);
  const std::streamoff n = f.tellg();
  if (n < 0) throw IoError(path, "cannot determine the file size");
  f.seekg(0, std::ios::beg);
  std::string s(static_cast<std::size_t>(n), '\0');
  if (n > 0 && !f.read(s.data(), n)) throw IoError(path, "read failed");
  return s;
}

inline std::string lowerExtension(const std::string& path) {
  std::string e = std::filesystem::path(path).extension().string();
  std::transform(e.begin(), e.end(), e.begin(), [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return e;
}

inline std::string lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return s;
}

inline bool isSpace(char c) { return c == ' ' || c == '\t' || c == '\r' || c == '\n' || c == '\v' || c == '\f'; }

inline std::string_view trim(std::string_view s) {
  while (!s.empty() && isSpace(s.front())) s.remove_prefix(1);
  while (!s.empty() && isSpace(s.back())) s.remove_suffix(1);
  return s;
}

/// Splits on whitespace.
inline std::vector<std::string_view> splitWs(std::string_view s) {
  std::vector<std::string_view> out;
  std::size_t i = 0;
  while (i < s.size()) {
    while (i < s.size() && isSpace(s[i])) ++i;
    std::size_t j = i;
    while (j < s.size() && !isSpace(s[j])) ++j;
    if (j > i) out.push_back(s.substr(i, j - i));
    i = j;
  }
  return out;
}

/// Splits on `sep`, trimming each piece.
inline std::vector<std::string_view> splitOn(std::string_view s, char sep) {
  std::vector<std::string_view> out;
  std::size_t i = 0;
  while (true) {
    std::size_t j = s.find(sep, i);
    if (j == std::string_view::npos) {
      out.push_back(trim(s.substr(i)));
      break;
    }
    out.push_back(trim(s.substr(i, j - i)));
    i = j + 1;
  }
  return out;
}

/// Parses the whole token as a floating-point number ("nan", "inf" accepted; a leading '+' too).
template <typename T>
inline bool parseFloat(std::string_view tok, T& v) {
  if (!tok.empty() && tok.front() == '+') tok.remove_prefix(1);
  if (tok.empty()) return false;
  const auto r = std::from_chars(tok.data(), tok.data() + tok.size(), v);
  return r.ec == std::errc() && r.ptr == tok.data() + tok.size();
}

/// Parses the whole token as an unsigned integer.
inline bool parseU64(std::string_view tok, std::uint64_t& v) {
  if (tok.empty()) return false;
  const auto r = std::from_chars(tok.data(), tok.data() + tok.size(), v);
  return r.ec == std::errc() && r.ptr == tok.data() + tok.size();
}

inline bool parseI64(std::string_view tok, std::int64_t& v) {
  if (!tok.empty() && tok.front() == '+') tok.remove_prefix(1);
  if (tok.empty()) return false;
  const auto r = std::from_chars(tok.data(), tok.data() + tok.size(), v);
  return r.ec == std::errc() && r.ptr == tok.data() + tok.size();
}

/// Shortest text that reads back to the same float/double.
template <typename T>
inline void appendNumber(std::string& out, T v) {
  char buf[64];
  const auto r = std::to_chars(buf, buf + sizeof(buf), v);
  out.append(buf, r.ptr);
}

/// Line iterator over a buffer (handles \n and \r\n); returns false at the end.
struct LineReader {
  std::string_view buf;
  std::size_t pos = 0;
  std::size_t line_no = 0;
  bool next(std::string_view& line) {
    if (pos >= buf.size()) return false;
    std::size_t e = buf.find('\n', pos);
    if (e == std::string_view::npos) e = buf.size();
    line = buf.substr(pos, e - pos);
    if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
    pos = e + 1;
    ++line_no;
    return true;
  }
};

}  // namespace vdbloc::io_detail
