#include "aero2/eval/plot.hpp"

#include <plstream.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <limits>
#include <map>
#include <mutex>
#include <stdexcept>
#include <system_error>
#include <type_traits>

namespace aero2::eval {

namespace {

constexpr int kBackground = 0;  // cmap0 index 0 is PLplot's background
constexpr int kInk = 1;         // axes, labels
constexpr int kGrid = 2;
constexpr int kFirstSeriesColour = 3;

// Fixed pixel bands around each panel, converted to PLplot's normalised page coordinates below.
constexpr double kFigureTitlePx = 56.0;
constexpr double kPanelTitlePx = 32.0;
constexpr double kTickLabelPx = 46.0;
constexpr double kXLabelPx = 30.0;
constexpr double kLeftPx = 100.0;
constexpr double kRightPx = 24.0;
constexpr double kColumnGapPx = 40.0;
constexpr double kDpi = 96.0;
// Absolute character height in mm (PLplot would otherwise scale text with the page size, so a tall figure
// would get large text); the scales passed with it are relative to this.
constexpr double kCharMm = 6.0;

struct Range {
  double lo = std::numeric_limits<double>::infinity();
  double hi = -std::numeric_limits<double>::infinity();
  void add(double v) {
    if (!std::isfinite(v)) return;
    lo = std::min(lo, v);
    hi = std::max(hi, v);
  }
  bool empty() const { return !(lo <= hi); }
};

// A range with a 5 % margin; a flat or empty one is widened so that the axes still have ticks.
Range padded(Range r) {
  if (r.empty()) return {0.0, 1.0};
  if (r.hi - r.lo < 1e-12) return {r.lo - 1.0, r.hi + 1.0};
  const double m = 0.05 * (r.hi - r.lo);
  return {r.lo - m, r.hi + m};
}

void validate(const Figure& f) {
  if (f.width < 160) throw std::invalid_argument("figure width below 160 px leaves no room for axes");
  if (f.columns < 1) throw std::invalid_argument("figure needs at least one column");
  for (const auto& p : f.panels) {
    if (p.height * f.height_per_panel < 80.0)
      throw std::invalid_argument("panel '" + p.title + "' is below 80 px tall");
    for (const auto& s : p.series)
      if (s.x.size() != s.y.size())
        throw std::invalid_argument("series '" + s.label + "' has " + std::to_string(s.x.size()) +
                                    " x values and " + std::to_string(s.y.size()) + " y values");
  }
}

// Colour indices into cmap0: the palette colour of each label (stable across panels), custom colours after.
class Colours {
 public:
  explicit Colours(const Figure& f) {
    std::size_t next_palette = 0;
    for (const auto& p : f.panels) {
      for (const auto& s : p.series) {
        const std::uint32_t rgb = s.rgb != 0 ? s.rgb : by_label(s.label, next_palette);
        if (index_.count(rgb) == 0) {
          index_[rgb] = kFirstSeriesColour + static_cast<int>(rgb_.size());
          rgb_.push_back(rgb);
        }
      }
    }
  }
  int of(const Series& s) const { return index_.at(s.rgb != 0 ? s.rgb : label_rgb_.at(s.label)); }
  // cmap0 of the page: background, ink, grid, then the series' colours.
  std::vector<std::uint32_t> cmap0() const {
    std::vector<std::uint32_t> c = {0xFFFFFF, 0x000000, 0xD8D8D8};
    c.insert(c.end(), rgb_.begin(), rgb_.end());
    return c;
  }

 private:
  std::uint32_t by_label(const std::string& label, std::size_t& next) {
    auto it = label_rgb_.find(label);
    if (it != label_rgb_.end()) return it->second;
    const std::uint32_t rgb = kPalette[next++ % std::size(kPalette)];
    label_rgb_[label] = rgb;
    return rgb;
  }
  std::map<std::string, std::uint32_t> label_rgb_;
  std::map<std::uint32_t, int> index_;
  std::vector<std::uint32_t> rgb_;
};

struct Layout {
  int width = 0, height = 0;
  std::vector<double> row_top_px;     // top of each row's band (panel title included)
  std::vector<double> row_height_px;  // data area height of each row
};

Layout layout(const Figure& f) {
  Layout l;
  l.width = f.width;
  const std::size_t cols = static_cast<std::size_t>(f.columns);
  const std::size_t rows = (f.panels.size() + cols - 1) / cols;
  double y = kFigureTitlePx;
  for (std::size_t r = 0; r < std::max<std::size_t>(rows, 1); ++r) {
    double h = 1.0;
    if (!f.panels.empty()) {
      h = 0.0;
      for (std::size_t c = 0; c < cols && r * cols + c < f.panels.size(); ++c)
        h = std::max(h, f.panels[r * cols + c].height);
    }
    const double data_px = h * f.height_per_panel - kPanelTitlePx - kTickLabelPx;
    l.row_top_px.push_back(y);
    l.row_height_px.push_back(data_px);
    y += kPanelTitlePx + data_px + kTickLabelPx;
  }
  l.height = static_cast<int>(std::ceil(y + kXLabelPx));
  return l;
}

void draw_lines(Page& page, const Series& s) {
  std::vector<double> xs, ys;
  auto flush = [&] {
    if (xs.size() >= 2) page.line(xs, ys);
    xs.clear();
    ys.clear();
  };
  for (std::size_t i = 0; i < s.x.size(); ++i) {
    if (!std::isfinite(s.x[i]) || !std::isfinite(s.y[i])) {
      flush();
      continue;
    }
    xs.push_back(s.x[i]);
    ys.push_back(s.y[i]);
  }
  flush();
}

void draw_legend(Page& page, const std::vector<Series>& shown, const Colours& colours) {
  std::vector<Page::LegendEntry> entries;
  for (const auto& s : shown)
    if (!s.label.empty()) entries.push_back({s.label, colours.of(s), s.dashed ? 2 : 1});
  if (entries.empty()) return;
  page.legend(entries, entries.size() > 4 ? 2 : 1);
}

// Draws the whole figure on one page.
void draw(Page& page, const Figure& f, const Layout& l, const Colours& colours) {
  const auto W = static_cast<double>(l.width);
  const auto H = static_cast<double>(l.height);

  Range xr;
  for (const auto& p : f.panels)
    for (const auto& s : p.series)
      for (double x : s.x) xr.add(x);
  xr = xr.empty() ? Range{0.0, 1.0} : (xr.hi - xr.lo < 1e-12 ? padded(xr) : xr);

  // Figure title and the shared x label, on the whole page.
  page.viewport(0.0, 1.0, 0.0, 1.0);
  page.window(0.0, 1.0, 0.0, 1.0);
  page.colour(kInk);
  page.text_scale(0.95);
  page.text(0.5, 1.0 - 0.55 * kFigureTitlePx / H, 1.0, 0.0, 0.5, f.title);
  page.text_scale(0.75);
  page.text(0.5, 0.45 * kXLabelPx / H, 1.0, 0.0, 0.5, f.x_label);

  const double cols = f.columns;
  const double col_w = (W - kLeftPx - kRightPx - (cols - 1.0) * (kColumnGapPx + kLeftPx)) / cols;
  for (std::size_t i = 0; i < f.panels.size(); ++i) {
    const Panel& p = f.panels[i];
    const std::size_t row = i / static_cast<std::size_t>(f.columns);
    const std::size_t col = i % static_cast<std::size_t>(f.columns);
    const double x0 = kLeftPx + static_cast<double>(col) * (col_w + kColumnGapPx + kLeftPx);
    const double top = l.row_top_px[row] + kPanelTitlePx;
    const double bottom = top + l.row_height_px[row];
    page.viewport(x0 / W, (x0 + col_w) / W, 1.0 - bottom / H, 1.0 - top / H);

    std::vector<Series> shown;
    Range yr;
    // Two points per pixel column keep every extreme that can be seen (and the SVG small).
    const auto points = static_cast<std::size_t>(std::max(2.0 * col_w, 200.0));
    for (const auto& s : p.series) {
      shown.push_back(envelope(s, std::min(points, kMaxPointsPerSeries)));
      for (double y : s.y) yr.add(y);
    }
    yr = padded(yr);
    if (p.y_min) yr.lo = *p.y_min;
    if (p.y_max) yr.hi = *p.y_max;
    if (!(yr.lo < yr.hi)) yr.hi = yr.lo + 1.0;
    Range pxr = xr;
    if (p.x_min) pxr.lo = *p.x_min;
    if (p.x_max) pxr.hi = *p.x_max;
    if (!(pxr.lo < pxr.hi)) pxr = xr;
    page.window(pxr.lo, pxr.hi, yr.lo, yr.hi);

    page.grid_and_axes();
    page.text_scale(0.7);
    page.side_text("l", 4.2, 0.5, 0.5, p.y_label);
    page.side_text("t", 0.8, 0.0, 0.0, p.title);
    page.pen_width(1.5);
    for (const auto& s : shown) {
      page.colour(colours.of(s));
      page.line_style(s.dashed ? 2 : 1);
      draw_lines(page, s);
    }
    page.line_style(1);
    page.pen_width(1.0);
    page.text_scale(0.6);
    draw_legend(page, shown, colours);
  }
}

void install_colours(plstream& pls, const PageSetup& setup) {
  pls.scmap0n(static_cast<PLINT>(setup.colours.size()));
  for (std::size_t i = 0; i < setup.colours.size(); ++i) {
    const std::uint32_t c = setup.colours[i];
    pls.scol0(static_cast<PLINT>(i), static_cast<PLINT>((c >> 16) & 0xff),
              static_cast<PLINT>((c >> 8) & 0xff), static_cast<PLINT>(c & 0xff));
  }
  if (setup.blue_ramp) {
    // Low values light, high dark.
    PLFLT pos[] = {0.0, 0.5, 1.0};
    PLFLT r[] = {0.97, 0.42, 0.03};
    PLFLT g[] = {0.98, 0.68, 0.19};
    PLFLT b[] = {0.90, 0.84, 0.42};
    pls.scmap1n(256);
    pls.scmap1l(true, 3, pos, r, g, b, nullptr);
  }
}

std::mutex& plot_mutex() {
  static std::mutex m;
  return m;
}

// PLplot exits the process when it cannot open its output file, so the path is checked first.
void check_writable(const std::filesystem::path& path) {
  std::ofstream probe(path, std::ios::binary | std::ios::trunc);
  if (!probe) throw std::runtime_error(path.string() + ": cannot open for writing");
}

}  // namespace

Series envelope(const Series& s, std::size_t max_points) {
  const std::size_t n = s.x.size();
  if (n <= max_points || max_points < 2) return s;
  Series out = s;
  out.x.clear();
  out.y.clear();
  const std::size_t buckets = max_points / 2;
  for (std::size_t b = 0; b < buckets; ++b) {
    const std::size_t from = b * n / buckets, to = (b + 1) * n / buckets;
    std::size_t lo = from, hi = from;
    bool broken = false;
    for (std::size_t i = from; i < to; ++i) {
      if (!std::isfinite(s.x[i]) || !std::isfinite(s.y[i])) {
        broken = true;
        continue;
      }
      if (!std::isfinite(s.y[lo]) || s.y[i] < s.y[lo]) lo = i;
      if (!std::isfinite(s.y[hi]) || s.y[i] > s.y[hi]) hi = i;
    }
    const std::size_t first = std::min(lo, hi), second = std::max(lo, hi);
    if (std::isfinite(s.y[first]) && std::isfinite(s.x[first])) {
      out.x.push_back(s.x[first]);
      out.y.push_back(s.y[first]);
    }
    if (second != first && std::isfinite(s.y[second]) && std::isfinite(s.x[second])) {
      out.x.push_back(s.x[second]);
      out.y.push_back(s.y[second]);
    }
    if (broken) {  // keep the gap
      out.x.push_back(std::numeric_limits<double>::quiet_NaN());
      out.y.push_back(std::numeric_limits<double>::quiet_NaN());
    }
  }
  return out;
}

void write_figure(const Figure& figure, const std::filesystem::path& stem) {
  validate(figure);
  const Colours colours(figure);
  const Layout l = layout(figure);
  write_pages(stem, PageSetup{l.width, l.height, colours.cmap0(), false},
              [&](Page& page) { draw(page, figure, l, colours); });
}

static_assert(std::is_same_v<PLFLT, double>, "Page passes doubles to PLplot as they are");

void Page::viewport(double x0, double x1, double y0, double y1) {
  pls_.vpor(x0, x1, y0, y1);
}
void Page::window(double x0, double x1, double y0, double y1) {
  pls_.wind(x0, x1, y0, y1);
}
void Page::colour(int index) {
  pls_.col0(index);
}
void Page::ramp_colour(double u) {
  pls_.col1(u);
}
void Page::text_scale(double scale) {
  pls_.schr(kCharMm, scale);
}
void Page::pen_width(double w) {
  pls_.width(w);
}
void Page::line_style(int style) {
  pls_.lsty(style);
}
void Page::fill_pattern(int pattern) {
  pls_.psty(pattern);
}
void Page::symbol_scale(double scale) {
  pls_.ssym(0.0, scale);
}
void Page::box(const char* x_options, double x_tick, int x_sub, const char* y_options, double y_tick,
               int y_sub) {
  pls_.box(x_options, x_tick, x_sub, y_options, y_tick, y_sub);
}
void Page::text(double x, double y, double dx, double dy, double justify, const std::string& s) {
  pls_.ptex(x, y, dx, dy, justify, s.c_str());
}
void Page::side_text(const char* side, double displacement, double position, double justify,
                     const std::string& s) {
  pls_.mtex(side, displacement, position, justify, s.c_str());
}
void Page::line(std::span<const double> x, std::span<const double> y) {
  pls_.line(static_cast<PLINT>(std::min(x.size(), y.size())), x.data(), y.data());
}
void Page::points(std::span<const double> x, std::span<const double> y, int symbol) {
  pls_.poin(static_cast<PLINT>(std::min(x.size(), y.size())), x.data(), y.data(), symbol);
}
void Page::fill(std::span<const double> x, std::span<const double> y) {
  pls_.fill(static_cast<PLINT>(std::min(x.size(), y.size())), x.data(), y.data());
}

void Page::grid_and_axes(const char* x_options) {
  colour(kGrid);
  pen_width(0.5);
  box("g", 0.0, 0, "g", 0.0, 0);
  colour(kInk);
  pen_width(1.0);
  text_scale(0.65);
  box(x_options, 0.0, 0, "bcnstv", 0.0, 0);
}

void Page::legend(const std::vector<LegendEntry>& entries, int columns) {
  const auto n = static_cast<PLINT>(entries.size());
  std::vector<PLINT> opt(entries.size(), PL_LEGEND_LINE), text_col(entries.size(), kInk), line_col, line_sty;
  std::vector<PLFLT> line_w(entries.size(), 2.0);
  std::vector<const char*> text;
  for (const auto& e : entries) {
    line_col.push_back(e.colour);
    line_sty.push_back(e.style);
    text.push_back(e.label.c_str());
  }
  PLFLT w = 0.0, h = 0.0;
  pls_.legend(&w, &h, PL_LEGEND_BACKGROUND | PL_LEGEND_BOUNDING_BOX,
              PL_POSITION_TOP | PL_POSITION_RIGHT | PL_POSITION_INSIDE, 0.01, 0.02, 0.05, kBackground, kGrid,
              1, 0, columns, n, opt.data(), 0.6, 0.75, 1.6, 0.0, text_col.data(), text.data(), nullptr,
              nullptr, nullptr, nullptr, line_col.data(), line_sty.data(), line_w.data(), nullptr, nullptr,
              nullptr, nullptr);
}

void write_pages(const std::filesystem::path& stem, const PageSetup& setup,
                 const std::function<void(Page&)>& draw) {
  const std::lock_guard<std::mutex> lock(plot_mutex());
  for (const auto& [device, ext] : {std::pair{"pngcairo", ".png"}, std::pair{"svg", ".svg"}}) {
    std::filesystem::path path = stem;
    path += ext;
    check_writable(path);
    {
      plstream pls;
      pls.sdev(device);
      pls.sfnam(path.c_str());
      pls.spage(kDpi, kDpi, setup.width, setup.height, 0, 0);
      install_colours(pls, setup);
      pls.init();
      pls.adv(0);
      pls.smaj(2.5, 1.0);  // tick lengths in mm (also page-size independent)
      pls.smin(1.2, 1.0);
      pls.schr(kCharMm, 1.0);
      Page page(pls, setup.width, setup.height);
      draw(page);
      pls.eop();
    }  // ~plstream ends the stream and closes the file
    std::error_code ec;
    if (std::filesystem::file_size(path, ec) == 0 || ec) {
      std::filesystem::remove(path, ec);
      throw std::runtime_error(path.string() + ": PLplot wrote nothing (" + device + " driver)");
    }
  }
}

}  // namespace aero2::eval
