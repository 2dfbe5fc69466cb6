// The command-line contract: every subcommand has --help, and bad input gives exactly one line on
// stderr and exit status 1.
#include <regex>
#include <set>
#include <sstream>

#include "test_support.hpp"

using vdbloc::test::runCli;

namespace {
/// Subcommand names listed by `vdbloc --help`.
std::set<std::string> subcommands(const std::filesystem::path& dir) {
  const auto r = runCli("--help", dir);
  std::set<std::string> names;
  std::istringstream is(r.out);
  std::string line;
  bool in = false;
  while (std::getline(is, line)) {
    if (line.rfind("SUBCOMMANDS", 0) == 0 || line.rfind("Subcommands", 0) == 0) { in = true; continue; }
    if (!in) continue;
    std::smatch m;
    if (std::regex_match(line, m, std::regex(R"(\s+([a-z0-9][a-z0-9-]*)\s.*)"))) names.insert(m[1]);
  }
  return names;
}
std::size_t lines(const std::string& s) { return static_cast<std::size_t>(std::count(s.begin(), s.end(), '\n')); }
}  // namespace

TEST(CliContract, EverySubcommandHasHelpAndOneLineErrors) {
  const auto dir = vdbloc::test::scratchDir("cli_contract");
  const auto names = subcommands(dir);
  ASSERT_GE(names.size(), 3u) << "could not list subcommands from vdbloc --help";
  for (const auto& n : names) {
    const auto h = runCli(n + " --help", dir);
    EXPECT_EQ(h.rc, 0) << n << " --help";
    EXPECT_NE(h.out.find("Usage"), std::string::npos) << n << " --help printed: " << h.out;
    const auto b = runCli(n + " --no-such-flag-xyz", dir);
    EXPECT_EQ(b.rc, 1) << n << ": " << b.err;
    EXPECT_EQ(lines(b.err), 1u) << n << " printed on stderr:\n" << b.err;
    EXPECT_EQ(b.err.rfind("vdbloc: error: ", 0), 0u) << n << ": " << b.err;
  }
}

TEST(CliContract, UnknownSubcommandAndMissingFile) {
  const auto dir = vdbloc::test::scratchDir("cli_contract2");
  auto r = runCli("no-such-command", dir);
  EXPECT_EQ(r.rc, 1);
  EXPECT_EQ(lines(r.err), 1u) << r.err;
  r = runCli("info /nonexistent/file.pcd", dir);
  EXPECT_EQ(r.rc, 1);
  EXPECT_EQ(lines(r.err), 1u) << r.err;
  EXPECT_NE(r.err.find("/nonexistent/file.pcd"), std::string::npos) << r.err;
}
