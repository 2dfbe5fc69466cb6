// Build-time helper: writes a SPIR-V binary as a C++ uint32_t array (see VdblocShaders.cmake).
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <iterator>
#include <vector>
int main(int argc, char** argv) {
  if (argc != 4) { std::fprintf(stderr, "usage: spv2cpp IN.spv OUT.cpp NAME\n"); return 2; }
  std::ifstream in(argv[1], std::ios::binary);
  std::vector<char> bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  if (!in.good() && !in.eof()) { std::fprintf(stderr, "spv2cpp: cannot read %s\n", argv[1]); return 1; }
  if (bytes.empty() || bytes.size() % 4 != 0) { std::fprintf(stderr, "spv2cpp: %s: not SPIR-V\n", argv[1]); return 1; }
  std::FILE* out = std::fopen(argv[2], "w");
  if (!out) { std::fprintf(stderr, "spv2cpp: cannot write %s\n", argv[2]); return 1; }
  const std::size_t n = bytes.size() / 4;
  std::fprintf(out, "// generated from %s\n#include <cstddef>\n#include <cstdint>\nnamespace vdbloc::vk::detail {\n"
               "extern const std::uint32_t kSpv_%s[];\nconst std::uint32_t kSpv_%s[] = {\n", argv[1], argv[3], argv[3]);
  for (std::size_t i = 0; i < n; ++i) {
    std::uint32_t w;
    std::memcpy(&w, bytes.data() + 4 * i, 4);
    std::fprintf(out, "0x%08xu,%s", w, (i % 8 == 7) ? "\n" : "");
  }
  std::fprintf(out, "};\nextern const std::size_t kSpvSize_%s;\nconst std::size_t kSpvSize_%s = %zu;\n}\n", argv[3], argv[3], n);
  return std::fclose(out) == 0 ? 0 : 1;
}
