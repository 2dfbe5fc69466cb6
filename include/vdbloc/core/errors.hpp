/// @file errors.hpp
/// @brief Typed exceptions thrown by vdbloc. Library code never calls exit().
///
/// Non-convergence of an algorithm is *not* an error: it is reported in result structs.
/// Exceptions are for bad input (files, arguments, units) and unavailable backends.
#pragma once

#include <stdexcept>
#include <string>

namespace vdbloc {

/// Base class of every vdbloc exception.
class Error : public std::runtime_error {
public:
  using std::runtime_error::runtime_error;
};

/// A file could not be read or written, or its content is malformed.
/// The message always names the file and the problem: "<path>: <problem>".
class IoError : public Error {
public:
  IoError(const std::string& path, const std::string& problem)
      : Error(path + ": " + problem), path_(path), problem_(problem) {}
  const std::string& path() const noexcept { return path_; }
  const std::string& problem() const noexcept { return problem_; }

private:
  std::string path_;
  std::string problem_;
};

/// An argument or an in-memory input is invalid (NaN points, empty clouds, bad sizes, units).
class InvalidInput : public Error {
public:
  using Error::Error;
};

/// A requested compute backend is not compiled in or no device answers.
class BackendUnavailable : public Error {
public:
  using Error::Error;
};

/// A configuration file or key is invalid.
class ConfigError : public Error {
public:
  using Error::Error;
};

}  // namespace vdbloc
