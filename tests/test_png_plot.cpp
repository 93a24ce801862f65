#include <unistd.h>

#include <array>
#include <catch2/catch.hpp>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <limits>
#include <numbers>
#include <stdexcept>
#include <string>
#include <vector>

#include "aero2/eval/png_plot.hpp"

using aero2::eval::Figure;
using aero2::eval::Image;
using aero2::eval::nice_ticks;
using aero2::eval::Panel;
using aero2::eval::PixelRect;
using aero2::eval::render;
using aero2::eval::Series;
using aero2::eval::write_png;

namespace {

constexpr std::uint32_t kColour = 0xD55E00;

std::uint32_t pixel(const Image& img, int x, int y) {
  const auto i =
      (static_cast<std::size_t>(y) * static_cast<std::size_t>(img.width) + static_cast<std::size_t>(x)) * 3;
  return (std::uint32_t{img.rgb[i]} << 16) | (std::uint32_t{img.rgb[i + 1]} << 8) | img.rgb[i + 2];
}

bool inside(const PixelRect& r, int x, int y) {
  return x >= r.x0 && x <= r.x1 && y >= r.y0 && y <= r.y1;
}

// Checks the nice_ticks contract: 1-2-5 step, evenly spaced, covering [lo, hi] without a whole spare step.
void check_ticks(double lo, double hi, int max_ticks) {
  INFO("lo=" << lo << " hi=" << hi << " max_ticks=" << max_ticks);
  const std::vector<double> t = nice_ticks(lo, hi, max_ticks);
  REQUIRE(t.size() >= 2);
  CHECK(static_cast<int>(t.size()) <= std::max(max_ticks, 2));
  const double step = t[1] - t[0];
  REQUIRE(step > 0.0);
  const double mantissa = step / std::pow(10.0, std::floor(std::log10(step)));
  CHECK((mantissa == Approx(1.0) || mantissa == Approx(2.0) || mantissa == Approx(5.0) ||
         mantissa == Approx(10.0)));
  for (std::size_t i = 1; i < t.size(); ++i) CHECK(t[i] - t[i - 1] == Approx(step).epsilon(1e-9));
  const double tol = step * 1e-9;
  const double a = std::min(lo, hi);
  const double b = std::max(lo, hi);
  CHECK(t.front() <= a + tol);
  CHECK(t.back() >= b - tol);
  if (a < b) {
    CHECK(t.front() > a - step);
    CHECK(t.back() < b + step);
  }
}

// Rows of the plot area that contain the colour, and whether it appears anywhere outside the area.
struct ColourScan {
  std::vector<int> rows;       // rows (absolute) with at least one pixel of the colour inside the area
  std::vector<int> row_count;  // pixels of the colour in each of those rows
  int outside = 0;
};

ColourScan scan(const Image& img, const PixelRect& area, std::uint32_t colour) {
  ColourScan s;
  for (int y = 0; y < img.height; ++y) {
    int n = 0;
    for (int x = 0; x < img.width; ++x) {
      if (pixel(img, x, y) != colour) continue;
      if (inside(area, x, y)) {
        ++n;
      } else {
        ++s.outside;
      }
    }
    if (n > 0) {
      s.rows.push_back(y);
      s.row_count.push_back(n);
    }
  }
  return s;
}

bool column_has(const Image& img, const PixelRect& area, int x, std::uint32_t colour) {
  for (int y = area.y0; y <= area.y1; ++y) {
    if (pixel(img, x, y) == colour) return true;
  }
  return false;
}

int column_of(const PixelRect& area, double x) {
  return area.x0 + static_cast<int>(std::lround(x * (area.x1 - area.x0)));
}

Figure one_series_figure(Series s, int width = 800) {
  Figure fig{"test", "x", {}, width, 300};
  fig.panels.push_back(Panel{"panel", "y", {std::move(s)}, std::nullopt, std::nullopt});
  return fig;
}

std::vector<double> linspace(double a, double b, std::size_t n) {
  std::vector<double> v(n);
  for (std::size_t i = 0; i < n; ++i)
    v[i] = a + (b - a) * static_cast<double>(i) / static_cast<double>(n - 1);
  return v;
}

}  // namespace

TEST_CASE("nice_ticks uses 1-2-5 steps covering the range", "[png_plot]") {
  check_ticks(0.0, 1.0, 6);
  check_ticks(0.0, 80.0, 10);
  check_ticks(-40.0, 42.0, 6);
  check_ticks(-7.3, -2.1, 5);
  check_ticks(-1e-6, 3e-6, 5);
  check_ticks(0.0013, 0.0047, 8);
  check_ticks(1e-12, 3.7e-12, 4);
  check_ticks(12345.0, 98765.0, 7);
  check_ticks(0.3, 0.7, 2);
  check_ticks(10.0, -10.0, 5);  // reversed bounds
  check_ticks(0.0, 1.0, 1);     // fewer than two ticks requested still covers the range

  SECTION("known values") {
    const auto t = nice_ticks(0.0, 1.0, 6);
    REQUIRE(t.size() == 6);
    CHECK(t[0] == Approx(0.0).margin(1e-15));
    CHECK(t[2] == Approx(0.4).epsilon(1e-15));
    CHECK(t[5] == Approx(1.0).epsilon(1e-15));
    const auto s = nice_ticks(0.0, 80.0, 10);
    REQUIRE(s.size() == 9);
    CHECK(s[1] == Approx(10.0));
    CHECK(s.back() == Approx(80.0));
  }
  SECTION("lo == hi is widened around the value") {
    for (double v : {0.0, 5.0, -3.0, 1e-9, 2.5e8}) {
      const auto t = nice_ticks(v, v, 5);
      INFO("v=" << v);
      REQUIRE(t.size() >= 2);
      CHECK(t.front() <= v);
      CHECK(t.back() >= v);
      CHECK(t.front() < t.back());
      check_ticks(v, v, 5);
    }
  }
  SECTION("non-finite input gives no ticks") {
    CHECK(nice_ticks(std::numeric_limits<double>::quiet_NaN(), 1.0, 5).empty());
    CHECK(nice_ticks(0.0, std::numeric_limits<double>::infinity(), 5).empty());
  }
}

TEST_CASE("a horizontal line at y=0 colours one band of rows inside the plot area only", "[png_plot]") {
  Series s;
  s.x = {0.0, 1.0};
  s.y = {0.0, 0.0};
  s.rgb = kColour;  // no label: no legend sample in the colour
  const Image img = render(one_series_figure(s));
  REQUIRE(img.width == 800);
  REQUIRE(img.rgb.size() == static_cast<std::size_t>(img.width) * static_cast<std::size_t>(img.height) * 3);
  REQUIRE(img.plot_areas.size() == 1);
  const PixelRect area = img.plot_areas[0];
  REQUIRE(area.x1 - area.x0 > 500);
  REQUIRE(area.y1 - area.y0 > 150);

  const ColourScan sc = scan(img, area, kColour);
  CHECK(sc.outside == 0);
  REQUIRE(!sc.rows.empty());
  // A 2-3 px pen: the band is that many consecutive rows, centred where y=0 maps (the middle of [-1, 1]).
  CHECK(sc.rows.size() >= 2);
  CHECK(sc.rows.size() <= 3);
  CHECK(sc.rows.back() - sc.rows.front() + 1 == static_cast<int>(sc.rows.size()));
  const double mid = 0.5 * (area.y0 + area.y1);
  CHECK(std::abs(0.5 * (sc.rows.front() + sc.rows.back()) - mid) <= 2.0);
  const int plot_w = area.x1 - area.x0 + 1;
  for (int n : sc.row_count) CHECK(n >= plot_w * 95 / 100);
}

TEST_CASE("lines are clipped to the plot area", "[png_plot]") {
  Series s;
  s.x = {0.0, 0.3, 0.6, 1.0};
  s.y = {-5.0, 5.0, 1e300, -1e300};
  s.rgb = kColour;
  Figure fig = one_series_figure(s);
  fig.panels[0].y_min = -1.0;
  fig.panels[0].y_max = 1.0;
  const Image img = render(fig);
  const ColourScan sc = scan(img, img.plot_areas[0], kColour);
  CHECK(sc.outside == 0);
  CHECK(!sc.rows.empty());
}

TEST_CASE("a steep line is continuous in every row and column it crosses", "[png_plot]") {
  Series s;
  s.x = {0.0, 1.0};
  s.y = {-1.0, 1.0};
  s.rgb = kColour;
  Figure fig = one_series_figure(s);
  fig.panels[0].y_min = -1.0;
  fig.panels[0].y_max = 1.0;
  const Image img = render(fig);
  const PixelRect a = img.plot_areas[0];
  for (int x = a.x0; x <= a.x1; ++x) {
    INFO("x=" << x);
    REQUIRE(column_has(img, a, x, kColour));
  }
  for (int y = a.y0; y <= a.y1; ++y) {
    int n = 0;
    for (int x = a.x0; x <= a.x1; ++x) n += pixel(img, x, y) == kColour ? 1 : 0;
    INFO("y=" << y);
    REQUIRE(n >= 2);  // at least the pen width
  }
}

TEST_CASE("NaN samples leave a gap in the line", "[png_plot]") {
  Series s;
  s.x = linspace(0.0, 1.0, 1001);
  s.y.assign(s.x.size(), 0.0);
  for (std::size_t i = 0; i < s.x.size(); ++i) {
    if (s.x[i] > 0.4 && s.x[i] < 0.6) s.y[i] = std::numeric_limits<double>::quiet_NaN();
  }
  s.rgb = kColour;
  const Image img = render(one_series_figure(s));
  const PixelRect a = img.plot_areas[0];
  CHECK(column_has(img, a, column_of(a, 0.2), kColour));
  CHECK(column_has(img, a, column_of(a, 0.39), kColour));
  CHECK(column_has(img, a, column_of(a, 0.61), kColour));
  CHECK(column_has(img, a, column_of(a, 0.8), kColour));
  for (int x = column_of(a, 0.42); x <= column_of(a, 0.58); ++x) {
    INFO("x=" << x);
    CHECK_FALSE(column_has(img, a, x, kColour));
  }
}

TEST_CASE("a dashed series alternates ink and gaps along the line", "[png_plot]") {
  Series s;
  s.x = {0.0, 1.0};
  s.y = {0.0, 0.0};
  s.rgb = kColour;
  s.dashed = true;
  const Image img = render(one_series_figure(s));
  const PixelRect a = img.plot_areas[0];
  int runs = 0;
  int inked = 0;
  bool prev = false;
  const int x0 = column_of(a, 0.1);
  const int x1 = column_of(a, 0.9);
  for (int x = x0; x <= x1; ++x) {
    const bool on = column_has(img, a, x, kColour);
    if (on && !prev) ++runs;
    inked += on ? 1 : 0;
    prev = on;
  }
  CHECK(runs >= 20);
  CHECK(inked > (x1 - x0) / 3);
  CHECK(inked < (x1 - x0) * 9 / 10);
}

TEST_CASE("long series are drawn as their per-column min/max envelope", "[png_plot]") {
  // 1000 periods over ~600 columns: every column holds a full period, so it must be inked from -1 to 1.
  Series s;
  s.x = linspace(0.0, 1.0, 300000);
  s.y.resize(s.x.size());
  for (std::size_t i = 0; i < s.x.size(); ++i) s.y[i] = std::sin(2.0 * std::numbers::pi * 1000.0 * s.x[i]);
  s.rgb = kColour;
  Figure fig = one_series_figure(s);
  fig.panels[0].y_min = -1.5;
  fig.panels[0].y_max = 1.5;
  const Image img = render(fig);
  const PixelRect a = img.plot_areas[0];
  const auto row_of = [&](double y) {
    return static_cast<int>(std::lround(a.y1 - (y + 1.5) / 3.0 * (a.y1 - a.y0)));
  };
  for (double fx : {0.1, 0.25, 0.5, 0.75, 0.9}) {
    const int x = column_of(a, fx);
    INFO("x=" << x);
    for (double y : {0.95, 0.5, 0.0, -0.5, -0.95}) CHECK(pixel(img, x, row_of(y)) == kColour);
    CHECK(pixel(img, x, row_of(1.3)) != kColour);
    CHECK(pixel(img, x, row_of(-1.3)) != kColour);
  }
}

TEST_CASE("palette colours follow the label across panels and the legend shows them", "[png_plot]") {
  Series a{"alpha", {0.0, 1.0}, {0.5, 0.5}, 0, false};
  Series b{"beta", {0.0, 1.0}, {-0.5, -0.5}, 0, false};
  Figure fig;
  fig.width = 900;
  fig.height_per_panel = 300;
  fig.panels.push_back(Panel{"one", "y", {a, b}, -1.0, 1.0});
  fig.panels.push_back(Panel{"two", "y", {b, a}, -1.0, 1.0});
  const Image img = render(fig);
  REQUIRE(img.plot_areas.size() == 2);
  const auto at = [&](std::size_t panel, double y) {
    const PixelRect& r = img.plot_areas[panel];
    const int row = static_cast<int>(std::lround(r.y1 - (y + 1.0) / 2.0 * (r.y1 - r.y0)));
    return pixel(img, (r.x0 + r.x1) / 2, row);
  };
  const std::uint32_t alpha = at(0, 0.5);
  const std::uint32_t beta = at(0, -0.5);
  CHECK(alpha != 0xFFFFFF);
  CHECK(beta != 0xFFFFFF);
  CHECK(alpha != beta);
  CHECK(at(1, 0.5) == alpha);
  CHECK(at(1, -0.5) == beta);
  // Legend samples: the colour also appears away from its own line's rows.
  const ColourScan sc = scan(img, img.plot_areas[0], alpha);
  const PixelRect& r0 = img.plot_areas[0];
  const int line_row = static_cast<int>(std::lround(r0.y1 - 0.75 * (r0.y1 - r0.y0)));
  bool off_line = false;
  for (int y : sc.rows) off_line = off_line || std::abs(y - line_row) > 3;
  CHECK(off_line);
  for (int y = 0; y < img.height; ++y) {
    for (int x = 0; x < img.width; ++x) {
      if (pixel(img, x, y) != alpha) continue;
      INFO("x=" << x << " y=" << y);
      REQUIRE((inside(img.plot_areas[0], x, y) || inside(img.plot_areas[1], x, y)));
    }
  }
}

TEST_CASE("empty figures, panels and series render empty axes", "[png_plot]") {
  SECTION("no panels") {
    const Image img = render(Figure{});
    CHECK(img.width == 1400);
    CHECK(img.height >= 380);
    CHECK(img.plot_areas.size() == 1);
    CHECK(img.rgb.size() == static_cast<std::size_t>(img.width) * static_cast<std::size_t>(img.height) * 3);
  }
  SECTION("empty panel and empty series") {
    Figure fig;
    fig.panels.push_back(Panel{"empty", "y", {}, std::nullopt, std::nullopt});
    fig.panels.push_back(Panel{"empty series", "y", {Series{"none", {}, {}, 0, false}}, std::nullopt, 2.0});
    Series nan_only{"nan", {std::numeric_limits<double>::quiet_NaN()}, {1.0}, 0, true};
    fig.panels.push_back(Panel{"nan only", "", {nan_only}, std::nullopt, std::nullopt});
    const Image img = render(fig);
    CHECK(img.plot_areas.size() == 3);
    // The frame is drawn around each empty plot area.
    const PixelRect& a = img.plot_areas[1];
    CHECK(pixel(img, a.x0 - 1, (a.y0 + a.y1) / 2) != 0xFFFFFF);
    CHECK(pixel(img, (a.x0 + a.x1) / 2, a.y1 + 1) != 0xFFFFFF);
  }
  SECTION("mismatched x and y lengths are rejected") {
    Figure fig;
    fig.panels.push_back(
        Panel{"bad", "y", {Series{"bad", {0.0, 1.0}, {0.0}, 0, false}}, std::nullopt, std::nullopt});
    CHECK_THROWS_AS(render(fig), std::invalid_argument);
  }
}

TEST_CASE("write_png writes a PNG whose IHDR matches the rendered size", "[png_plot]") {
  Series s{"sine", linspace(0.0, 10.0, 500), {}, 0, false};
  for (double x : s.x) s.y.push_back(std::sin(x));
  Figure fig = one_series_figure(s, 640);
  const Image img = render(fig);
  const std::filesystem::path path =
      std::filesystem::temp_directory_path() / ("aero2_test_png_plot_" + std::to_string(::getpid()) + ".png");
  write_png(fig, path);
  std::ifstream in(path, std::ios::binary);
  const std::vector<unsigned char> bytes{std::istreambuf_iterator<char>(in),
                                         std::istreambuf_iterator<char>()};
  in.close();
  std::filesystem::remove(path);
  REQUIRE(bytes.size() > 33);
  const std::array<unsigned char, 8> signature = {137, 80, 78, 71, 13, 10, 26, 10};
  CHECK(std::equal(signature.begin(), signature.end(), bytes.begin()));
  CHECK(std::string(bytes.begin() + 12, bytes.begin() + 16) == "IHDR");
  const auto be32 = [&](std::size_t i) {
    return (std::uint32_t{bytes[i]} << 24) | (std::uint32_t{bytes[i + 1]} << 16) |
           (std::uint32_t{bytes[i + 2]} << 8) | std::uint32_t{bytes[i + 3]};
  };
  CHECK(be32(16) == static_cast<std::uint32_t>(img.width));
  CHECK(be32(20) == static_cast<std::uint32_t>(img.height));
  CHECK(bytes[24] == 8);  // bit depth
  CHECK(bytes[25] == 2);  // colour type RGB
}

TEST_CASE("write_png to an unwritable path throws with the path in the message", "[png_plot]") {
  Figure fig;
  CHECK_THROWS_AS(write_png(fig, "/nonexistent/dir/x.png"), std::runtime_error);
  CHECK_THROWS_WITH(write_png(fig, "/nonexistent/dir/x.png"), Catch::Contains("/nonexistent/dir/x.png"));
  CHECK_FALSE(std::filesystem::exists("/nonexistent/dir/x.png"));
}
