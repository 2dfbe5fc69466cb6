// A small progress bar on stderr for long CLI work (header-only; any subcommand may use it).
//
//   vdbloc::cli::ProgressBar bar("survey");
//   for (...) bar.update(done / total);      // thread-safe, redraws at most ~10 times a second
//   bar.finish();                            // final 100 % line (also done by the destructor)
//
// It draws only when stderr is a terminal (pass `enabled` to force it on or off); stdout stays free
// for results (--json). The label may be changed with update(fraction, "next stage").
#pragma once

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <mutex>
#include <string>

namespace vdbloc::cli {

class ProgressBar {
public:
  explicit ProgressBar(std::string label, int enabled = -1)
      : label_(std::move(label)), enabled_(enabled < 0 ? ::isatty(2) != 0 : enabled != 0), start_(Clock::now()) {}
  ProgressBar(const ProgressBar&) = delete;
  ProgressBar& operator=(const ProgressBar&) = delete;
  ~ProgressBar() { finish(); }

  /// fraction in [0, 1]; a new non-empty label starts a new line for the next stage.
  void update(double fraction, const std::string& label = {}) {
    if (!enabled_) return;
    std::lock_guard<std::mutex> lock(mutex_);
    if (!label.empty() && label != label_) {
      if (drawn_) draw(last_fraction_, true);
      label_ = label;
      drawn_ = false;
      stage_start_ = Clock::now();
    }
    fraction = std::clamp(fraction, 0.0, 1.0);
    last_fraction_ = fraction;
    const auto now = Clock::now();
    if (drawn_ && fraction < 1.0 && now - last_draw_ < std::chrono::milliseconds(100)) return;
    last_draw_ = now;
    draw(fraction, false);
  }
  /// Draws the final state and ends the line (idempotent).
  void finish() {
    if (!enabled_) return;
    std::lock_guard<std::mutex> lock(mutex_);
    if (finished_) return;
    finished_ = true;
    if (drawn_) draw(last_fraction_, true);
  }
  bool enabled() const noexcept { return enabled_; }

private:
  using Clock = std::chrono::steady_clock;
  void draw(double f, bool newline) {
    constexpr int kWidth = 30;
    const int filled = static_cast<int>(f * kWidth + 0.5);
    std::string bar(static_cast<std::size_t>(filled), '#');
    bar.resize(kWidth, '.');
    const double el = std::chrono::duration<double>(Clock::now() - stage_start_).count();
    std::fprintf(stderr, "\r%-10s [%s] %5.1f%% %6.1fs%s", label_.c_str(), bar.c_str(), 100.0 * f, el, newline ? "\n" : "");
    std::fflush(stderr);
    drawn_ = !newline;
  }

  std::string label_;
  bool enabled_;
  bool drawn_ = false, finished_ = false;
  double last_fraction_ = 0.0;
  Clock::time_point start_, stage_start_ = Clock::now(), last_draw_{};
  std::mutex mutex_;
};

}  // namespace vdbloc::cli
