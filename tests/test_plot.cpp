// The PLplot figure writer (eval/src/plot.cpp): the min/max envelope that keeps figures small, the output
// files, determinism (the same figure gives the same bytes, also from another process) and its errors.
#include <sys/wait.h>
#include <unistd.h>

#include <catch2/catch.hpp>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <sstream>
#include <string>

#include "aero2/eval/plot.hpp"

namespace {

using aero2::eval::envelope;
using aero2::eval::Figure;
using aero2::eval::Panel;
using aero2::eval::Series;
using aero2::eval::write_figure;

std::string slurp(const std::filesystem::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream bytes;
  bytes << in.rdbuf();
  return bytes.str();
}

std::filesystem::path temp_dir(const std::string& name) {
  auto d =
      std::filesystem::temp_directory_path() / ("aero2_test_plot_" + name + "_" + std::to_string(::getpid()));
  std::filesystem::remove_all(d);
  std::filesystem::create_directories(d);
  return d;
}

Series sine(const std::string& label, std::size_t n, double amplitude) {
  Series s;
  s.label = label;
  for (std::size_t i = 0; i < n; ++i) {
    const double t = 0.002 * static_cast<double>(i);
    s.x.push_back(t);
    s.y.push_back(amplitude * std::sin(2.0 * t) + (i % 50 == 0 ? 0.5 : 0.0));
  }
  return s;
}

Figure two_panel_figure() {
  Figure f;
  f.title = "test figure θ − r";
  f.x_label = "time [s]";
  Panel a{"pitch", "pitch [deg]", {sine("lqi", 40000, 10.0), sine("mpc", 40000, 8.0)}};
  Series ref = sine("reference r", 40000, 9.0);
  ref.dashed = true;
  ref.rgb = 0x404040;
  a.series.push_back(ref);
  Panel b{"voltage", "u [V]", {sine("ppo", 800, 24.0)}};
  b.height = 0.6;
  f.panels = {a, b};
  f.columns = 1;
  return f;
}

}  // namespace

TEST_CASE("envelope keeps every bucket's extremes in time order and at most max_points samples", "[plot]") {
  const Series s = sine("x", 40000, 1.0);
  const Series e = envelope(s, 4000);
  REQUIRE(e.x.size() <= 4000);
  REQUIRE(e.x.size() >= 2000);
  for (std::size_t i = 1; i < e.x.size(); ++i) REQUIRE(e.x[i] > e.x[i - 1]);
  // The 0.5 spikes every 50 samples survive decimation by 20: the maximum is the signal's maximum.
  double max_s = -1e9, max_e = -1e9, min_s = 1e9, min_e = 1e9;
  for (double v : s.y) max_s = std::max(max_s, v), min_s = std::min(min_s, v);
  for (double v : e.y) max_e = std::max(max_e, v), min_e = std::min(min_e, v);
  CHECK(max_e == max_s);
  CHECK(min_e == min_s);
  CHECK(e.label == "x");
}

TEST_CASE("envelope leaves short series alone and keeps the gap of a non-finite sample", "[plot]") {
  const Series shorter = sine("x", 100, 1.0);
  CHECK(envelope(shorter, 4000).y == shorter.y);
  Series gap = sine("x", 10000, 1.0);
  gap.y[5000] = std::numeric_limits<double>::quiet_NaN();
  const Series e = envelope(gap, 1000);
  std::size_t nans = 0;
  for (double v : e.y) nans += std::isnan(v) ? 1 : 0;
  CHECK(nans == 1);
}

TEST_CASE(
    "write_figure writes a PNG and an SVG, byte-identical for the same figure, also from another process",
    "[plot]") {
  const auto dir = temp_dir("det");
  const Figure f = two_panel_figure();
  write_figure(f, dir / "a");
  write_figure(f, dir / "b");
  const pid_t child = ::fork();
  REQUIRE(child >= 0);
  if (child == 0) {
    try {
      write_figure(f, dir / "c");
    } catch (...) {
      ::_exit(1);
    }
    ::_exit(0);
  }
  int status = 0;
  REQUIRE(::waitpid(child, &status, 0) == child);
  REQUIRE(WIFEXITED(status));
  REQUIRE(WEXITSTATUS(status) == 0);

  const std::string png = slurp(dir / "a.png"), svg = slurp(dir / "a.svg");
  REQUIRE(png.size() > 1000);
  CHECK(png.compare(0, 8, "\x89PNG\r\n\x1a\n") == 0);
  CHECK(svg.find("<svg") != std::string::npos);
  CHECK(svg.find("</svg>") != std::string::npos);
  CHECK(slurp(dir / "b.png") == png);
  CHECK(slurp(dir / "b.svg") == svg);
  CHECK(slurp(dir / "c.png") == png);
  CHECK(slurp(dir / "c.svg") == svg);
  // The envelope bounds the vector file: 3 series of 40,000 samples would be several MB of path data.
  CHECK(svg.size() < 1'500'000);

  Figure other = f;
  other.panels[1].series[0].y[10] += 5.0;
  write_figure(other, dir / "d");
  CHECK(slurp(dir / "d.svg") != svg);
  std::filesystem::remove_all(dir);
}

TEST_CASE("write_figure refuses a bad figure and names an unwritable path", "[plot]") {
  Figure f = two_panel_figure();
  f.panels[0].series[0].y.pop_back();
  CHECK_THROWS_WITH(write_figure(f, "/tmp/unused"),
                    Catch::Contains("'lqi'") && Catch::Contains("40000 x values"));
  f = two_panel_figure();
  f.width = 100;
  CHECK_THROWS_AS(write_figure(f, "/tmp/unused"), std::invalid_argument);
  f = two_panel_figure();
  f.columns = 0;
  CHECK_THROWS_AS(write_figure(f, "/tmp/unused"), std::invalid_argument);
  CHECK_THROWS_WITH(write_figure(two_panel_figure(), "/nonexistent_dir_aero2/fig"),
                    Catch::Contains("/nonexistent_dir_aero2/fig.png"));
}

TEST_CASE("an empty figure and empty panels still render axes", "[plot]") {
  const auto dir = temp_dir("empty");
  Figure f;
  f.title = "empty";
  write_figure(f, dir / "none");
  f.panels = {Panel{"no series", "y", {}}, Panel{"", "", {Series{"flat", {0.0, 1.0}, {2.0, 2.0}}}}};
  f.columns = 2;
  write_figure(f, dir / "two");
  CHECK(std::filesystem::file_size(dir / "none.png") > 0);
  CHECK(std::filesystem::file_size(dir / "two.svg") > 0);
  std::filesystem::remove_all(dir);
}
