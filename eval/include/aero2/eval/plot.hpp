// The one PLplot front-end (Debian libplplot-dev) of the product: the line-chart figures of the evaluation
// and the trainer (Figure, write_figure: a grid of panels, each with its own axes) and the pages other
// figures draw themselves (Page, write_pages: aero2-sweep's heatmaps and lines, sweep/src/figures.cpp).
// Each is written as PNG (for the docs) and SVG (vector, for papers), byte-identical for the same input
// (tests/test_plot.cpp); docs/architecture.md says why PLplot. PLplot's header stays in eval/src/plot.cpp.
//
// Not real-time code. PLplot keeps global state: every page is drawn under one process-wide mutex.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <optional>
#include <span>
#include <string>
#include <utility>
#include <vector>

class plstream;  // PLplot's C++ stream (plstream.h), only ever behind Page

namespace aero2::eval {

struct Series {
  std::string label;  // empty: not listed in the legend
  std::vector<double> x;
  std::vector<double> y;  // same length as x; a non-finite x or y breaks the line there
  // 0xRRGGBB; 0 picks from the palette. Palette colours are assigned per label across the whole figure, so
  // one controller keeps its colour in every panel.
  std::uint32_t rgb = 0;
  bool dashed = false;
};

struct Panel {
  Panel() = default;
  Panel(std::string title_, std::string y_label_, std::vector<Series> series_, double height_ = 1.0)
      : title(std::move(title_)), y_label(std::move(y_label_)), series(std::move(series_)), height(height_) {}

  std::string title;
  std::string y_label;
  std::vector<Series> series;
  std::optional<double> y_min, y_max;  // unset: from the data, with a small margin
  // Unset: the figure's shared x range. Set: this panel's own (a zoom beside the whole run,
  // docs/identification.md's figure); series outside it are clipped by the viewport.
  std::optional<double> x_min, x_max;
  double height = 1.0;  // relative to the other panels of its row's figure
};

struct Figure {
  std::string title;
  std::string x_label;
  // Laid out row by row, `columns` panels per row; a row is as tall as its tallest panel. The x range is the
  // union of all series (every panel shares it unless it sets its own).
  std::vector<Panel> panels;
  int columns = 1;
  int width = 1400;            // pixels of the PNG; the SVG has the same size in px
  int height_per_panel = 380;  // pixels per unit of Panel::height
};

// Okabe–Ito colours (0xRRGGBB): distinguishable with the common colour-vision deficiencies and in greyscale
// print; the series colours of every figure, in this order.
inline constexpr std::uint32_t kPalette[] = {0x0072B2, 0xD55E00, 0x009E73, 0xCC79A7,
                                             0xE69F00, 0x56B4E9, 0x000000};

// Series longer than this are reduced to their per-bucket min/max envelope before drawing (a 40,000-sample
// run would otherwise make a 5-MB SVG for ~1,400 pixel columns). The envelope keeps every extreme.
inline constexpr std::size_t kMaxPointsPerSeries = 4000;

// The extremes of each of max_points/2 equal-count buckets, in time order; the input unchanged when it is
// not longer than max_points. Non-finite samples are kept (they break the line).
Series envelope(const Series& s, std::size_t max_points = kMaxPointsPerSeries);

// Writes `stem`.png and `stem`.svg. Throws std::invalid_argument for a width below 160, a panel height
// below 80, columns < 1, or a series whose x and y differ in length; std::runtime_error naming the path
// when a file cannot be written (a partly written file is removed).
void write_figure(const Figure& figure, const std::filesystem::path& stem);

struct PageSetup {
  int width = 0, height = 0;  // pixels of the PNG; the SVG has the same size in px
  // cmap0 (0xRRGGBB): index 0 the background, 1 the ink, 2 the grid (legend boxes); the rest the page's.
  std::vector<std::uint32_t> colours;
  // cmap1 for ramp_colour(): the heatmaps' light-to-dark blue (readable in greyscale); off: PLplot's.
  bool blue_ramp = false;
};

// A page being drawn: PLplot's calls in PLplot's terms (viewport in normalised page coordinates 0…1, window
// in world coordinates, colours by index into PageSetup::colours, text and symbol sizes as scales of the
// figures' one character height, 6 mm at 96 dpi). Valid only inside write_pages' draw callback.
class Page {
 public:
  int width() const noexcept { return width_; }  // pixels
  int height() const noexcept { return height_; }

  void viewport(double x0, double x1, double y0, double y1);  // plvpor
  void window(double x0, double x1, double y0, double y1);    // plwind
  void colour(int index);                                     // plcol0: index into PageSetup::colours
  void ramp_colour(double u);                                 // plcol1: 0 … 1 along PageSetup::blue_ramp
  void text_scale(double scale);                              // plschr with the figures' character height
  void pen_width(double w);                                   // plwidth
  void line_style(int style);                                 // pllsty: 1 solid, 2 dashed
  void fill_pattern(int pattern);                             // plpsty: 0 solid, 3 hatched
  void symbol_scale(double scale);                            // plssym
  // plbox: PLplot's option letters ("bcnst", "g", ...).
  void box(const char* x_options, double x_tick, int x_sub, const char* y_options, double y_tick, int y_sub);
  void text(double x, double y, double dx, double dy, double justify, const std::string& s);  // plptex
  void side_text(const char* side, double displacement, double position, double justify,
                 const std::string& s);                                           // plmtex
  void line(std::span<const double> x, std::span<const double> y);                // plline
  void points(std::span<const double> x, std::span<const double> y, int symbol);  // plpoin
  void fill(std::span<const double> x, std::span<const double> y);                // plfill
  // The line charts' frame in the current window: the light grid (colour 2), then the box with ticks and
  // numbers in the ink (colour 1, text scale 0.65); x_options as box() takes them, y "bcnstv".
  void grid_and_axes(const char* x_options = "bcnst");

  // A boxed legend of lines inside the top right corner of the viewport, in `columns` columns; colours are
  // indices as colour() takes; the box is drawn in colour 2 on colour 0 (PageSetup's grid and background).
  struct LegendEntry {
    std::string label;
    int colour = 1;
    int style = 1;  // as line_style()
  };
  void legend(const std::vector<LegendEntry>& entries, int columns);

 private:
  friend void write_pages(const std::filesystem::path&, const PageSetup&, const std::function<void(Page&)>&);
  Page(plstream& pls, int width, int height) : pls_(pls), width_(width), height_(height) {}
  plstream& pls_;
  int width_, height_;
};

// Draws `stem`.png, then `stem`.svg: each a fresh PLplot stream set up from `setup`, then draw(page).
// Throws std::runtime_error naming the path when a file cannot be written (a file PLplot left empty is
// removed); what draw throws propagates.
void write_pages(const std::filesystem::path& stem, const PageSetup& setup,
                 const std::function<void(Page&)>& draw);

}  // namespace aero2::eval
