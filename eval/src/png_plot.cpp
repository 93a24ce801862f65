#include "aero2/eval/png_plot.hpp"

#include <png.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <limits>
#include <map>
#include <stdexcept>
#include <string_view>

#include "bitmap_font.hpp"

namespace aero2::eval {
namespace {

struct Rgb {
  std::uint8_t r = 0, g = 0, b = 0;
};

constexpr Rgb rgb_of(std::uint32_t v) {
  return {static_cast<std::uint8_t>((v >> 16) & 0xFF), static_cast<std::uint8_t>((v >> 8) & 0xFF),
          static_cast<std::uint8_t>(v & 0xFF)};
}

// Okabe & Ito's colour-blind-safe set without its yellow (too faint on white) and black (reserved for
// text and easily confused with a dark reference line), extended by two of Paul Tol's muted colours.
constexpr std::array<std::uint32_t, 8> kPalette = {0x0072B2, 0xD55E00, 0x009E73, 0xCC79A7,
                                                   0xE69F00, 0x56B4E9, 0x882255, 0x999933};
constexpr Rgb kBackground = rgb_of(0xFFFFFF);
constexpr Rgb kText = rgb_of(0x202020);
constexpr Rgb kFrame = rgb_of(0x404040);
constexpr Rgb kGrid = rgb_of(0xE4E4E4);
constexpr Rgb kLegendBorder = rgb_of(0xA0A0A0);

constexpr int kMinWidth = 160;
constexpr int kMaxWidth = 20000;
constexpr int kMinPanelHeight = 80;
constexpr int kMaxPanelHeight = 20000;
constexpr double kMaxPixels = 100e6;
// Pixel coordinates are clamped to this before clipping so that far-off-scale values cannot overflow the
// integer rasteriser; the visible part of such a segment is then vertical to within a pixel anyway.
constexpr double kCoordLimit = 1e7;

bool contains(const PixelRect& r, int x, int y) {
  return x >= r.x0 && x <= r.x1 && y >= r.y0 && y <= r.y1;
}

PixelRect grow(const PixelRect& r, int by) {
  return {r.x0 - by, r.y0 - by, r.x1 + by, r.y1 + by};
}

class Canvas {
 public:
  Canvas(int width, int height)
      : width_(width),
        height_(height),
        rgb_(static_cast<std::size_t>(width) * static_cast<std::size_t>(height) * 3U, 0xFF),
        full_{0, 0, width - 1, height - 1},
        clip_(full_) {}

  void set_clip(const PixelRect& r) {
    clip_ = {std::max(r.x0, full_.x0), std::max(r.y0, full_.y0), std::min(r.x1, full_.x1),
             std::min(r.y1, full_.y1)};
  }
  void reset_clip() { clip_ = full_; }

  // While set, every pixel drawn inside `area` is also marked in `mask` (row-major over `area`); the
  // legend uses it to find the corner with the least data under it.
  void set_mask(std::vector<std::uint8_t>* mask, const PixelRect& area) {
    mask_ = mask;
    mask_area_ = area;
  }

  void put(int x, int y, Rgb c) {
    if (!contains(clip_, x, y)) return;
    std::uint8_t* p =
        &rgb_[(static_cast<std::size_t>(y) * static_cast<std::size_t>(width_) + static_cast<std::size_t>(x)) *
              3U];
    p[0] = c.r;
    p[1] = c.g;
    p[2] = c.b;
    if (mask_ != nullptr && contains(mask_area_, x, y)) {
      const int w = mask_area_.x1 - mask_area_.x0 + 1;
      (*mask_)[static_cast<std::size_t>(y - mask_area_.y0) * static_cast<std::size_t>(w) +
               static_cast<std::size_t>(x - mask_area_.x0)] = 1;
    }
  }

  void fill(const PixelRect& r, Rgb c) {
    for (int y = std::max(r.y0, clip_.y0); y <= std::min(r.y1, clip_.y1); ++y) {
      for (int x = std::max(r.x0, clip_.x0); x <= std::min(r.x1, clip_.x1); ++x) put(x, y, c);
    }
  }

  // One-pixel outline just outside `r`.
  void outline(const PixelRect& r, Rgb c) {
    fill({r.x0 - 1, r.y0 - 1, r.x1 + 1, r.y0 - 1}, c);
    fill({r.x0 - 1, r.y1 + 1, r.x1 + 1, r.y1 + 1}, c);
    fill({r.x0 - 1, r.y0, r.x0 - 1, r.y1}, c);
    fill({r.x1 + 1, r.y0, r.x1 + 1, r.y1}, c);
  }

  Image release() && {
    Image img;
    img.width = width_;
    img.height = height_;
    img.rgb = std::move(rgb_);
    return img;
  }

 private:
  int width_;
  int height_;
  std::vector<std::uint8_t> rgb_;
  PixelRect full_;
  PixelRect clip_;
  std::vector<std::uint8_t>* mask_ = nullptr;
  PixelRect mask_area_;
};

// ---------------------------------------------------------------------------------------------------------
// Text

// Labels come from config files and may carry UTF-8 (e.g. a degree sign); decoding keeps one glyph per
// character instead of one '?' per byte.
std::u32string decode_utf8(std::string_view s) {
  std::u32string out;
  out.reserve(s.size());
  std::size_t i = 0;
  while (i < s.size()) {
    const auto b = static_cast<unsigned char>(s[i]);
    const std::size_t len = b < 0x80           ? 1
                            : (b >> 5) == 0x6  ? 2
                            : (b >> 4) == 0xE  ? 3
                            : (b >> 3) == 0x1E ? 4
                                               : 0;
    bool ok = len != 0 && i + len <= s.size();
    char32_t cp = len == 1 ? b : (b & (0x7FU >> len));
    for (std::size_t k = 1; ok && k < len; ++k) {
      const auto c = static_cast<unsigned char>(s[i + k]);
      ok = (c & 0xC0) == 0x80;
      cp = (cp << 6) | (c & 0x3FU);
    }
    if (!ok) {
      out.push_back(U'?');
      ++i;
    } else {
      out.push_back(cp);
      i += len;
    }
  }
  return out;
}

int text_width(std::string_view s, int scale) {
  const auto n = static_cast<int>(decode_utf8(s).size());
  return n == 0 ? 0 : (n * font::kCellWidth - 1) * scale;
}

enum class TextDir { right, up };

// right: (x, y) is the top-left corner of the capital height. up: the text is turned a quarter turn
// counter-clockwise and reads bottom to top; (x, y) is its left edge (the capital tops) and its start.
void draw_text(Canvas& c, int x, int y, std::string_view s, int scale, Rgb colour,
               TextDir dir = TextDir::right) {
  const std::u32string text = decode_utf8(s);
  for (std::size_t i = 0; i < text.size(); ++i) {
    const font::Glyph& g = font::glyph(text[i]);
    const int advance = static_cast<int>(i) * font::kCellWidth;
    for (int row = 0; row < font::kGlyphHeight; ++row) {
      const unsigned bits = g[static_cast<std::size_t>(row)];
      for (int col = 0; col < font::kGlyphWidth; ++col) {
        if ((bits & (1U << (font::kGlyphWidth - 1 - col))) == 0) continue;
        if (dir == TextDir::right) {
          const int px = x + (advance + col) * scale;
          const int py = y + row * scale;
          c.fill({px, py, px + scale - 1, py + scale - 1}, colour);
        } else {
          const int px = x + row * scale;
          const int py = y - (advance + col + 1) * scale;
          c.fill({px, py, px + scale - 1, py + scale - 1}, colour);
        }
      }
    }
  }
}

// ---------------------------------------------------------------------------------------------------------
// Lines

struct Pen {
  Rgb colour;
  int width = 2;
  bool dashed = false;
  double dash_on = 0.0;
  double dash_off = 0.0;
  double phase = 0.0;  // distance travelled along the dash pattern, carried across segments

  bool ink() const { return !dashed || std::fmod(phase, dash_on + dash_off) < dash_on; }
};

void stamp(Canvas& c, int x, int y, const Pen& pen) {
  const int lo = -(pen.width - 1) / 2;
  for (int dy = lo; dy < lo + pen.width; ++dy) {
    for (int dx = lo; dx < lo + pen.width; ++dx) c.put(x + dx, y + dy, pen.colour);
  }
}

// Liang-Barsky: shrinks [t0, t1] to the part of the segment inside r; false if nothing is left.
bool clip_segment(double x0, double y0, double x1, double y1, const PixelRect& r, double& t0, double& t1) {
  const double dx = x1 - x0;
  const double dy = y1 - y0;
  const std::array<double, 4> p = {-dx, dx, -dy, dy};
  const std::array<double, 4> q = {x0 - r.x0, r.x1 - x0, y0 - r.y0, r.y1 - y0};
  t0 = 0.0;
  t1 = 1.0;
  for (std::size_t k = 0; k < 4; ++k) {
    if (p[k] == 0.0) {
      if (q[k] < 0.0) return false;
      continue;
    }
    const double t = q[k] / p[k];
    if (p[k] < 0.0) {
      t0 = std::max(t0, t);
    } else {
      t1 = std::min(t1, t);
    }
    if (t0 > t1) return false;
  }
  return true;
}

// Bresenham with a square pen: continuous at any slope and at least pen.width pixels thick.
void draw_line(Canvas& c, double fx0, double fy0, double fx1, double fy1, Pen& pen, const PixelRect& bounds) {
  fx0 = std::clamp(fx0, -kCoordLimit, kCoordLimit);
  fy0 = std::clamp(fy0, -kCoordLimit, kCoordLimit);
  fx1 = std::clamp(fx1, -kCoordLimit, kCoordLimit);
  fy1 = std::clamp(fy1, -kCoordLimit, kCoordLimit);
  const double len = std::hypot(fx1 - fx0, fy1 - fy0);
  double t0 = 0.0;
  double t1 = 1.0;
  if (!clip_segment(fx0, fy0, fx1, fy1, bounds, t0, t1)) {
    pen.phase += len;
    return;
  }
  pen.phase += t0 * len;
  int x0 = static_cast<int>(std::lround(fx0 + t0 * (fx1 - fx0)));
  int y0 = static_cast<int>(std::lround(fy0 + t0 * (fy1 - fy0)));
  const int x1 = static_cast<int>(std::lround(fx0 + t1 * (fx1 - fx0)));
  const int y1 = static_cast<int>(std::lround(fy0 + t1 * (fy1 - fy0)));
  const int dx = std::abs(x1 - x0);
  const int dy = -std::abs(y1 - y0);
  const int sx = x0 < x1 ? 1 : -1;
  const int sy = y0 < y1 ? 1 : -1;
  const int steps = std::max(dx, -dy);
  const double step_len = steps > 0 ? len * (t1 - t0) / steps : 0.0;
  int err = dx + dy;
  for (;;) {
    if (pen.ink()) stamp(c, x0, y0, pen);
    if (x0 == x1 && y0 == y1) break;
    const int e2 = 2 * err;
    if (e2 >= dy) {
      err += dy;
      x0 += sx;
    }
    if (e2 <= dx) {
      err += dx;
      y0 += sy;
    }
    pen.phase += step_len;
  }
  pen.phase += (1.0 - t1) * len;
}

// ---------------------------------------------------------------------------------------------------------
// Axes

struct Range {
  double lo = 0.0;
  double hi = 1.0;
};

// A zero-width range cannot be mapped to pixels; widen it around its value.
Range widen_degenerate(double lo, double hi) {
  if (lo > hi) std::swap(lo, hi);
  const double mag = std::max(std::abs(lo), std::abs(hi));
  if (hi - lo > mag * 1e-12 && hi > lo) return {lo, hi};
  const double mid = 0.5 * (lo + hi);
  const double d = mid == 0.0 ? 1.0 : std::abs(mid) * 0.1;
  return {mid - d, mid + d};
}

struct Mapping {
  Range x;
  Range y;
  PixelRect area;

  double px(double v) const { return area.x0 + (v - x.lo) / (x.hi - x.lo) * (area.x1 - area.x0); }
  double py(double v) const { return area.y1 - (v - y.lo) / (y.hi - y.lo) * (area.y1 - area.y0); }
};

std::string format_tick(double v, double step) {
  if (std::abs(v) < step * 1e-9) v = 0.0;  // no "-0" or 1e-17 residue at the origin
  std::array<char, 48> buf{};
  const double mag = std::max(std::abs(v), step);
  if (mag >= 1e7 || step < 1e-5) {
    // Enough significant digits to tell neighbouring ticks apart.
    const int digits =
        std::clamp(static_cast<int>(std::floor(std::log10(mag)) - std::floor(std::log10(step))) + 1, 1, 15);
    (void)std::snprintf(buf.data(), buf.size(), "%.*g", digits, v);
  } else {
    const int decimals = std::max(0, static_cast<int>(-std::floor(std::log10(step) + 1e-9)));
    (void)std::snprintf(buf.data(), buf.size(), "%.*f", decimals, v);
  }
  return buf.data();
}

struct Ticks {
  std::vector<double> values;
  std::vector<std::string> labels;
};

// Ticks inside the range only: the axis limits follow the data, not the tick grid. The covering set usually
// has one tick beyond each end, hence the two extra.
Ticks make_ticks(const Range& r, int max_inside) {
  const std::vector<double> all = nice_ticks(r.lo, r.hi, max_inside + 2);
  Ticks t;
  if (all.size() < 2) return t;
  const double step = all[1] - all[0];
  const double tol = step * 1e-9;
  for (double v : all) {
    if (v < r.lo - tol || v > r.hi + tol) continue;
    t.values.push_back(v);
    t.labels.push_back(format_tick(v, step));
  }
  return t;
}

int widest(const std::vector<std::string>& labels, int scale) {
  int w = 0;
  for (const auto& l : labels) w = std::max(w, text_width(l, scale));
  return w;
}

// ---------------------------------------------------------------------------------------------------------
// Series

// Decimates to one vertical min/max span per pixel column, joined column to column from the last sample of
// one to the first of the next. This draws exactly the pixels every segment would, at a cost linear in the
// samples plus the plot width, so 300,000-sample runs render in milliseconds.
void draw_series(Canvas& c, const Series& s, const Mapping& m, Pen pen) {
  const PixelRect bounds = grow(m.area, pen.width);
  struct Column {
    long index = 0;
    double first = 0.0, last = 0.0, lo = 0.0, hi = 0.0;
  };
  Column cur;
  bool have_cur = false;
  bool have_prev = false;
  double prev_x = 0.0;
  double prev_y = 0.0;
  const auto flush = [&] {
    if (!have_cur) return;
    const auto cx = static_cast<double>(cur.index);
    if (have_prev) draw_line(c, prev_x, prev_y, cx, cur.first, pen, bounds);
    draw_line(c, cx, cur.lo, cx, cur.hi, pen, bounds);
    prev_x = cx;
    prev_y = cur.last;
    have_prev = true;
    have_cur = false;
  };
  const std::size_t n = s.x.size();
  for (std::size_t i = 0; i < n; ++i) {
    const double x = s.x[i];
    const double y = s.y[i];
    if (!std::isfinite(x) || !std::isfinite(y)) {
      flush();
      have_prev = false;  // the gap: nothing joins the samples either side
      continue;
    }
    const long col = std::lround(m.px(x));
    const double py = std::clamp(m.py(y), -kCoordLimit, kCoordLimit);
    if (have_cur && col == cur.index) {
      cur.last = py;
      cur.lo = std::min(cur.lo, py);
      cur.hi = std::max(cur.hi, py);
    } else {
      flush();
      cur = {col, py, py, py, py};
      have_cur = true;
    }
  }
  flush();
}

// ---------------------------------------------------------------------------------------------------------
// Layout

struct Style {
  int scale = 1;  // text and spacing unit; 2 at the default 1400-px width
  int pad = 8;
  int tick_len = 4;
  int line_h = font::kCellHeight;
  int cap_h = font::kCapHeight;
  int line_width = 2;
  double dash_on = 6.0;
  double dash_off = 4.0;
  int legend_sample = 24;
};

Style make_style(int width) {
  Style st;
  st.scale = std::max(1, width / 700);
  st.pad = 8 * st.scale;
  st.tick_len = 4 * st.scale;
  st.line_h = font::kCellHeight * st.scale;
  st.cap_h = font::kCapHeight * st.scale;
  st.line_width = std::max(2, st.scale);
  st.dash_on = 6.0 * st.scale;
  st.dash_off = 4.0 * st.scale;
  st.legend_sample = 24 * st.scale;
  return st;
}

Range x_range_of(const std::vector<Panel>& panels) {
  double lo = std::numeric_limits<double>::infinity();
  double hi = -lo;
  for (const auto& p : panels) {
    for (const auto& s : p.series) {
      for (std::size_t i = 0; i < s.x.size(); ++i) {
        if (!std::isfinite(s.x[i]) || !std::isfinite(s.y[i])) continue;
        lo = std::min(lo, s.x[i]);
        hi = std::max(hi, s.x[i]);
      }
    }
  }
  if (!(lo <= hi)) return {0.0, 1.0};
  return widen_degenerate(lo, hi);
}

Range y_range_of(const Panel& p) {
  double lo = std::numeric_limits<double>::infinity();
  double hi = -lo;
  for (const auto& s : p.series) {
    for (std::size_t i = 0; i < s.y.size(); ++i) {
      if (!std::isfinite(s.x[i]) || !std::isfinite(s.y[i])) continue;
      lo = std::min(lo, s.y[i]);
      hi = std::max(hi, s.y[i]);
    }
  }
  if (!(lo <= hi)) {
    lo = 0.0;
    hi = 1.0;
  } else if (hi > lo) {
    // A margin keeps extremes off the frame, where they would be hidden under it.
    const double margin = 0.05 * (hi - lo);
    lo -= margin;
    hi += margin;
  }
  if (p.y_min && std::isfinite(*p.y_min)) lo = *p.y_min;
  if (p.y_max && std::isfinite(*p.y_max)) hi = *p.y_max;
  return widen_degenerate(lo, hi);
}

// Colours by label across the figure so that each controller keeps one colour in every panel.
std::vector<std::vector<Rgb>> assign_colours(const std::vector<Panel>& panels) {
  std::map<std::string, std::uint32_t> by_label;
  for (const auto& p : panels) {
    for (const auto& s : p.series) {
      if (s.rgb != 0 && !s.label.empty()) by_label.emplace(s.label, s.rgb);
    }
  }
  std::size_t next = 0;
  std::vector<std::vector<Rgb>> out;
  for (const auto& p : panels) {
    auto& colours = out.emplace_back();
    for (const auto& s : p.series) {
      std::uint32_t v = s.rgb;
      if (v == 0) {
        const auto it = s.label.empty() ? by_label.end() : by_label.find(s.label);
        if (it != by_label.end()) {
          v = it->second;
        } else {
          v = kPalette[next++ % kPalette.size()];
          if (!s.label.empty()) by_label.emplace(s.label, v);
        }
      }
      colours.push_back(rgb_of(v));
    }
  }
  return out;
}

void draw_legend(Canvas& c, const Panel& panel, const std::vector<Rgb>& colours, const PixelRect& area,
                 const std::vector<std::uint8_t>& mask, const Style& st) {
  std::vector<std::size_t> entries;
  int label_w = 0;
  for (std::size_t i = 0; i < panel.series.size(); ++i) {
    if (panel.series[i].label.empty()) continue;
    entries.push_back(i);
    label_w = std::max(label_w, text_width(panel.series[i].label, st.scale));
  }
  if (entries.empty()) return;
  const int inner = st.pad / 2;
  const int entry_h = st.line_h + st.scale;
  const int box_w = inner + st.legend_sample + inner + label_w + inner;
  const int box_h = inner + static_cast<int>(entries.size()) * entry_h + inner - st.scale;
  const int gap = st.pad / 2;
  // Candidate corners in order of preference; the first with the least data under it wins.
  const std::array<PixelRect, 4> corners = {
      PixelRect{area.x1 - gap - box_w + 1, area.y0 + gap, area.x1 - gap, area.y0 + gap + box_h - 1},
      PixelRect{area.x0 + gap, area.y0 + gap, area.x0 + gap + box_w - 1, area.y0 + gap + box_h - 1},
      PixelRect{area.x1 - gap - box_w + 1, area.y1 - gap - box_h + 1, area.x1 - gap, area.y1 - gap},
      PixelRect{area.x0 + gap, area.y1 - gap - box_h + 1, area.x0 + gap + box_w - 1, area.y1 - gap}};
  const int area_w = area.x1 - area.x0 + 1;
  PixelRect box = corners[0];
  long best = std::numeric_limits<long>::max();
  for (const auto& r : corners) {
    long covered = 0;
    for (int y = std::max(r.y0, area.y0); y <= std::min(r.y1, area.y1); ++y) {
      for (int x = std::max(r.x0, area.x0); x <= std::min(r.x1, area.x1); ++x) {
        covered += mask[static_cast<std::size_t>(y - area.y0) * static_cast<std::size_t>(area_w) +
                        static_cast<std::size_t>(x - area.x0)];
      }
    }
    if (covered < best) {
      best = covered;
      box = r;
    }
  }
  c.set_clip(area);
  c.fill(box, kBackground);
  c.outline({box.x0 + 1, box.y0 + 1, box.x1 - 1, box.y1 - 1}, kLegendBorder);
  int y = box.y0 + inner;
  for (std::size_t i : entries) {
    const Series& s = panel.series[i];
    Pen pen{colours[i], std::max(2, st.line_width), s.dashed, st.dash_on, st.dash_off, 0.0};
    const int mid = y + st.cap_h / 2;
    const int x0 = box.x0 + inner;
    draw_line(c, x0, mid, x0 + st.legend_sample - 1, mid, pen, grow(area, pen.width));
    draw_text(c, x0 + st.legend_sample + inner, y, s.label, st.scale, kText);
    y += entry_h;
  }
  c.reset_clip();
}

}  // namespace

std::vector<double> nice_ticks(double lo, double hi, int max_ticks) {
  if (!std::isfinite(lo) || !std::isfinite(hi)) return {};
  const Range r = widen_degenerate(lo, hi);
  max_ticks = std::clamp(max_ticks, 2, 10000);
  const double span = r.hi - r.lo;
  if (!std::isfinite(span)) return {r.lo, r.hi};  // beyond what any step can cover in double
  int e = static_cast<int>(std::floor(std::log10(span / (max_ticks - 1))));
  constexpr std::array<int, 3> kMantissas = {1, 2, 5};
  // The first exponent tried is at most one decade below the answer, so this ends within a few rounds.
  for (int round = 0; round < 8; ++round, ++e) {
    const double decade = std::pow(10.0, std::abs(e));
    for (int m : kMantissas) {
      const double step = e >= 0 ? m * decade : m / decade;
      // The slack absorbs division residue (0.3 / 0.1 = 2.9999...) that would add a needless tick.
      const double k0 = std::floor(r.lo / step + 1e-9);
      const double k1 = std::ceil(r.hi / step - 1e-9);
      if (k1 - k0 + 1.0 > max_ticks) continue;
      const int count = static_cast<int>(k1 - k0) + 1;
      std::vector<double> ticks;
      ticks.reserve(static_cast<std::size_t>(count));
      for (int i = 0; i < count; ++i) {
        // k * m is an exact integer; one multiplication or division by an exact power of ten then gives
        // the double nearest to the decimal tick, so labels print without residue.
        const double k = k0 + i;
        ticks.push_back(e >= 0 ? k * m * decade : k * m / decade);
      }
      return ticks;
    }
  }
  return {r.lo, r.hi};
}

Image render(const Figure& figure) {
  if (figure.width < kMinWidth || figure.width > kMaxWidth) {
    throw std::invalid_argument("figure width " + std::to_string(figure.width) + " outside [" +
                                std::to_string(kMinWidth) + ", " + std::to_string(kMaxWidth) + "]");
  }
  if (figure.height_per_panel < kMinPanelHeight || figure.height_per_panel > kMaxPanelHeight) {
    throw std::invalid_argument("figure panel height " + std::to_string(figure.height_per_panel) +
                                " outside [" + std::to_string(kMinPanelHeight) + ", " +
                                std::to_string(kMaxPanelHeight) + "]");
  }
  for (const auto& p : figure.panels) {
    for (const auto& s : p.series) {
      if (s.x.size() != s.y.size()) {
        throw std::invalid_argument("series '" + s.label + "' has " + std::to_string(s.x.size()) +
                                    " x values but " + std::to_string(s.y.size()) + " y values");
      }
    }
  }

  const std::vector<Panel> empty_axes(1);
  const std::vector<Panel>& panels = figure.panels.empty() ? empty_axes : figure.panels;
  const Style st = make_style(figure.width);
  const int width = figure.width;
  const int hpp = figure.height_per_panel;

  // Title: as large as 1.5x the body text allows, shrunk until it fits the width.
  int title_scale = st.scale + 1;
  while (title_scale > 1 && text_width(figure.title, title_scale) > width - 2 * st.pad) --title_scale;
  const int title_h =
      figure.title.empty() ? st.pad / 2 : st.pad + title_scale * font::kCellHeight + st.pad / 2;
  const int xlabel_h = figure.x_label.empty() ? 0 : st.line_h + st.pad / 2;
  const int height = title_h + static_cast<int>(panels.size()) * hpp + xlabel_h + st.pad / 2;
  if (static_cast<double>(width) * height > kMaxPixels) {
    throw std::invalid_argument("figure of " + std::to_string(width) + "x" + std::to_string(height) +
                                " pixels is too large");
  }

  const int top_m = st.pad + st.line_h + st.pad / 2;
  const int bottom_m = st.tick_len + st.pad / 2 + st.line_h + st.pad / 2;
  const int plot_h = std::max(8, hpp - top_m - bottom_m);

  // Y ticks first: their label widths set the left margin, which all panels share so the x axes align.
  std::vector<Range> y_ranges;
  std::vector<Ticks> y_ticks;
  int y_label_w = 0;
  bool any_y_title = false;
  for (const auto& p : panels) {
    y_ranges.push_back(y_range_of(p));
    y_ticks.push_back(make_ticks(y_ranges.back(), std::clamp(2 * plot_h / (5 * st.cap_h), 2, 12)));
    y_label_w = std::max(y_label_w, widest(y_ticks.back().labels, st.scale));
    any_y_title = any_y_title || !p.y_label.empty();
  }
  const int left = st.pad + (any_y_title ? st.line_h + st.pad : 0) + y_label_w + st.tick_len + st.pad / 2;

  // X ticks: as many as fit with a clear gap between neighbouring labels.
  const Range xr = x_range_of(panels);
  const int est_plot_w = std::max(8, width - left - 3 * st.pad);
  Ticks x_ticks;
  for (int max_x = std::clamp(est_plot_w / (40 * st.scale), 2, 20); max_x >= 2; --max_x) {
    x_ticks = make_ticks(xr, max_x);
    if (x_ticks.values.size() < 2) break;
    const double px_per_tick =
        est_plot_w * (x_ticks.values[1] - x_ticks.values[0]) / std::max(xr.hi - xr.lo, 1e-300);
    if (px_per_tick >= widest(x_ticks.labels, st.scale) + 3 * st.pad) break;
  }
  const int last_x_label_w = x_ticks.labels.empty() ? 0 : text_width(x_ticks.labels.back(), st.scale);
  const int right = std::max(2 * st.pad, last_x_label_w / 2 + st.pad);

  Canvas canvas(width, height);
  Image meta;
  const std::vector<std::vector<Rgb>> colours = assign_colours(panels);

  if (!figure.title.empty()) {
    draw_text(canvas, (width - text_width(figure.title, title_scale)) / 2, st.pad, figure.title, title_scale,
              kText);
  }

  for (std::size_t pi = 0; pi < panels.size(); ++pi) {
    const Panel& panel = panels[pi];
    const int top = title_h + static_cast<int>(pi) * hpp;
    const PixelRect area{left, top + top_m, std::max(left + 8, width - right - 1), top + top_m + plot_h - 1};
    meta.plot_areas.push_back(area);
    const Mapping map{xr, y_ranges[pi], area};
    const Ticks& yt = y_ticks[pi];

    canvas.set_clip(area);
    for (double v : x_ticks.values) {
      const int x = static_cast<int>(std::lround(map.px(v)));
      canvas.fill({x, area.y0, x, area.y1}, kGrid);
    }
    for (double v : yt.values) {
      const int y = static_cast<int>(std::lround(map.py(v)));
      canvas.fill({area.x0, y, area.x1, y}, kGrid);
    }

    std::vector<std::uint8_t> mask(static_cast<std::size_t>(area.x1 - area.x0 + 1) *
                                   static_cast<std::size_t>(area.y1 - area.y0 + 1));
    canvas.set_mask(&mask, area);
    for (std::size_t si = 0; si < panel.series.size(); ++si) {
      const Series& s = panel.series[si];
      draw_series(canvas, s, map,
                  Pen{colours[pi][si], st.line_width, s.dashed, st.dash_on, st.dash_off, 0.0});
    }
    canvas.set_mask(nullptr, area);
    canvas.reset_clip();

    canvas.outline(area, kFrame);
    for (std::size_t k = 0; k < x_ticks.values.size(); ++k) {
      const int x = static_cast<int>(std::lround(map.px(x_ticks.values[k])));
      canvas.fill({x, area.y1 + 2, x, area.y1 + 1 + st.tick_len}, kFrame);
      const int w = text_width(x_ticks.labels[k], st.scale);
      const int tx = std::clamp(x - w / 2, 0, width - w);
      draw_text(canvas, tx, area.y1 + 2 + st.tick_len + st.pad / 2, x_ticks.labels[k], st.scale, kText);
    }
    for (std::size_t k = 0; k < yt.values.size(); ++k) {
      const int y = static_cast<int>(std::lround(map.py(yt.values[k])));
      canvas.fill({area.x0 - 1 - st.tick_len, y, area.x0 - 2, y}, kFrame);
      const int w = text_width(yt.labels[k], st.scale);
      draw_text(canvas, area.x0 - 1 - st.tick_len - st.pad / 2 - w, y - st.cap_h / 2, yt.labels[k], st.scale,
                kText);
    }
    if (!panel.title.empty()) {
      const int w = text_width(panel.title, st.scale);
      draw_text(canvas, std::max(0, (area.x0 + area.x1 - w) / 2), top + st.pad, panel.title, st.scale, kText);
    }
    if (!panel.y_label.empty()) {
      const int w = text_width(panel.y_label, st.scale);
      draw_text(canvas, st.pad, std::min(height - 1, (area.y0 + area.y1 + w) / 2), panel.y_label, st.scale,
                kText, TextDir::up);
    }
    draw_legend(canvas, panel, colours[pi], area, mask, st);
  }

  if (!figure.x_label.empty()) {
    const PixelRect& last = meta.plot_areas.back();
    const int w = text_width(figure.x_label, st.scale);
    draw_text(canvas, std::max(0, (last.x0 + last.x1 - w) / 2),
              title_h + static_cast<int>(panels.size()) * hpp, figure.x_label, st.scale, kText);
  }

  Image img = std::move(canvas).release();
  img.plot_areas = std::move(meta.plot_areas);
  return img;
}

void write_png(const Figure& figure, const std::filesystem::path& path) {
  const Image img = render(figure);
  png_image image;
  std::memset(&image, 0, sizeof image);
  image.version = PNG_IMAGE_VERSION;
  image.width = static_cast<png_uint_32>(img.width);
  image.height = static_cast<png_uint_32>(img.height);
  image.format = PNG_FORMAT_RGB;
  // The simplified API owns its setjmp and frees everything before returning; on a failed write it also
  // removes the partial file.
  if (png_image_write_to_file(&image, path.c_str(), 0, img.rgb.data(), img.width * 3, nullptr) == 0) {
    const std::string cause = image.message[0] != '\0' ? image.message : "unknown libpng error";
    png_image_free(&image);
    throw std::runtime_error("cannot write PNG " + path.string() + ": " + cause);
  }
}

}  // namespace aero2::eval
