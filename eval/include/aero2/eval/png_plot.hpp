// Self-contained line-chart renderer for the evaluation figures: stacked panels sharing one x axis, written
// as 8-bit RGB PNG through libpng. No plotting library or external program is involved, so figures render
// identically on every lab machine; text uses a built-in bitmap font.
#pragma once

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

namespace aero2::eval {

struct Series {
  std::string label;  // empty: not listed in the legend
  std::vector<double> x;
  std::vector<double> y;  // same length as x; a non-finite x or y breaks the line there
  // 0xRRGGBB; 0 picks from the palette (so pure black needs e.g. 0x010101). Palette colours are assigned per
  // label across the whole figure, so one controller keeps its colour in every panel.
  std::uint32_t rgb = 0;
  bool dashed = false;
};

struct Panel {
  std::string title;
  std::string y_label;
  std::vector<Series> series;
  std::optional<double> y_min, y_max;  // unset: from the data, with a small margin
};

struct Figure {
  std::string title;
  std::string x_label;
  std::vector<Panel> panels;  // stacked top to bottom; x range = union of all series
  int width = 1400;
  int height_per_panel = 380;
};

// Pixel rectangle, inclusive bounds.
struct PixelRect {
  int x0 = 0, y0 = 0, x1 = 0, y1 = 0;
};

struct Image {
  int width = 0;
  int height = 0;
  std::vector<std::uint8_t> rgb;  // row-major, 3 bytes per pixel
  // Data area of each panel (inside the frame), top to bottom; lets tests and callers locate the data.
  std::vector<PixelRect> plot_areas;
};

// Renders the figure. A figure without panels renders one empty set of axes. Throws std::invalid_argument
// for a width below 160 or a panel height below 80 (no room for axes), an image above 100 megapixels, or a
// series whose x and y differ in length.
Image render(const Figure& figure);

// Renders and writes an 8-bit RGB PNG. Throws std::runtime_error naming the path and the cause on failure
// (cannot open, libpng error); a partly written file is removed.
void write_png(const Figure& figure, const std::filesystem::path& path);

// "Nice" tick values with a 1-2-5 step covering [lo, hi]: the first tick is <= lo and the last >= hi, with at
// most max(max_ticks, 2) ticks. lo == hi is widened around the value; lo > hi is swapped. Non-finite
// input gives no ticks.
std::vector<double> nice_ticks(double lo, double hi, int max_ticks);

}  // namespace aero2::eval
