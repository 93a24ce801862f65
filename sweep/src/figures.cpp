#include "aero2/sweep/figures.hpp"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <limits>
#include <map>

#include "aero2/eval/plot.hpp"

namespace aero2::sweep {

namespace {

namespace fs = std::filesystem;

// The conventions of eval/src/plot.cpp: cmap0 index 0 the white background, 1 the ink, 2 the grid, and the
// Okabe–Ito colours per controller.
constexpr int kInk = 1;
constexpr int kFault = 3;     // faulted points and cells
constexpr int kWhiteInk = 4;  // text on dark cells
constexpr int kFirstSeries = 5;

struct Metric {
  const char* stem;
  const char* title;
  double Row::*value;
};
constexpr Metric kMetrics[] = {
    {"profile_error", "80-s run: mean |θ − r| [deg]", &Row::profile_error_deg},
    {"worst_steady_error", "worst |e∞| over the eight steps [deg]", &Row::worst_steady_error_deg},
};

template <class Draw>
void write_both(const fs::path& stem, int width, int height, std::size_t series, Draw draw) {
  eval::PageSetup setup{width, height, {0xFFFFFF, 0x000000, 0xD8D8D8, 0xC00000, 0xFFFFFF}, true};
  for (std::size_t i = 0; i < series; ++i)
    setup.colours.push_back(eval::kPalette[i % std::size(eval::kPalette)]);
  eval::write_pages(stem, setup, [&](eval::Page& page) {
    draw(page, static_cast<double>(page.width()), static_cast<double>(page.height()));
  });
}

// Values of one key in order of first appearance (the grid's order).
std::vector<std::string> distinct(const std::vector<Row>& rows, std::size_t key) {
  std::vector<std::string> out;
  for (const auto& r : rows)
    if (std::find(out.begin(), out.end(), r.values[key]) == out.end()) out.push_back(r.values[key]);
  return out;
}

bool parse_number(const std::string& s, double& v) {
  char* end = nullptr;
  v = std::strtod(s.c_str(), &end);
  return end != s.c_str() && *end == '\0' && std::isfinite(v);
}

std::string cell_text(double v) {
  char buf[32];
  const double a = std::abs(v);
  // Below 0.01 two significant digits (LQI's e∞ is 0.0007°, not "0.00").
  std::snprintf(buf, sizeof buf,
                a >= 100 ? "%.0f" : (a >= 10 ? "%.1f" : (a >= 0.01 || a == 0 ? "%.2f" : "%.2g")), v);
  return buf;
}

void page_title(eval::Page& page, double H, const std::string& title, const std::string& subtitle) {
  page.viewport(0.0, 1.0, 0.0, 1.0);
  page.window(0.0, 1.0, 0.0, 1.0);
  page.colour(kInk);
  page.text_scale(0.95);
  page.text(0.5, 1.0 - 30.0 / H, 1.0, 0.0, 0.5, title);
  page.text_scale(0.65);
  page.text(0.5, 1.0 - 56.0 / H, 1.0, 0.0, 0.5, subtitle);
}

HeatmapScale colour_scale(const std::vector<Row>& rows, const Metric& m) {
  std::vector<double> values;
  for (const auto& r : rows)
    if (r.status == "ok") values.push_back(r.*m.value);
  return HeatmapScale::of(values);
}

// The colour bar right of the panels: the ramp and its numbers, from the same scale as the cells.
void colour_bar(eval::Page& page, const HeatmapScale& scale, double x0, double W, double y0, double y1,
                double H) {
  constexpr double kBarPx = 22.0;
  page.viewport(x0 / W, (x0 + kBarPx) / W, y0 / H, y1 / H);
  const double a = scale.axis(scale.lo), b = scale.axis(scale.hi);
  page.window(0.0, 1.0, a, b);
  constexpr int kSteps = 64;
  for (int k = 0; k < kSteps; ++k) {
    const double f0 = static_cast<double>(k) / kSteps, f1 = static_cast<double>(k + 1) / kSteps;
    double cx[] = {0.0, 1.0, 1.0, 0.0},
           cy[] = {a + f0 * (b - a), a + f0 * (b - a), a + f1 * (b - a), a + f1 * (b - a)};
    page.ramp_colour((f0 + f1) / 2.0);
    page.fill(cx, cy);
  }
  page.colour(kInk);
  page.text_scale(0.55);
  page.box("bc", 0.0, 0, scale.log ? "bcmstvl" : "bcmstv", 0.0, 0);
}

// Two keys: x the first, y the second; one panel per controller, all on one colour scale with its bar (the
// numbers are also written in the cells).
void heatmap(const Plan& plan, const std::vector<Row>& rows, const Metric& m, const fs::path& stem) {
  const auto xs = distinct(rows, 0), ys = distinct(rows, 1);
  const auto& ctrls = plan.controllers;
  const HeatmapScale scale = colour_scale(rows, m);
  constexpr double kPanelPx = 400.0, kLeft = 130.0, kGap = 150.0, kTop = 110.0, kBottom = 90.0, kBar = 130.0;
  const double cell_w = std::max(40.0, kPanelPx / static_cast<double>(xs.size()));
  const double cell_h = std::max(34.0, 320.0 / static_cast<double>(ys.size()));
  const double pw = cell_w * static_cast<double>(xs.size()), ph = cell_h * static_cast<double>(ys.size());
  const double natural =
      kLeft + static_cast<double>(ctrls.size()) * pw + static_cast<double>(ctrls.size() - 1) * kGap + kBar;
  // At least as wide as the subtitle (one panel: a training sweep's), the panels centred in it.
  const int width = static_cast<int>(std::max(natural, 760.0));
  const double left = kLeft + (static_cast<double>(width) - natural) / 2.0;
  const int height = static_cast<int>(kTop + ph + kBottom);
  write_both(stem, width, height, ctrls.size(), [&](eval::Page& page, double W, double H) {
    page_title(page, H, m.title,
               std::string("one colour scale for every panel") + (scale.log ? " (logarithmic)" : "") +
                   ", light: low; hatched FAULT: the run faulted; blank: not run");
    for (std::size_t c = 0; c < ctrls.size(); ++c) {
      const double x0 = left + static_cast<double>(c) * (pw + kGap);
      page.viewport(x0 / W, (x0 + pw) / W, kBottom / H, (kBottom + ph) / H);
      page.window(0.0, static_cast<double>(xs.size()), 0.0, static_cast<double>(ys.size()));
      for (const auto& r : rows) {
        if (r.controller != ctrls[c]) continue;
        const auto i = static_cast<double>(std::find(xs.begin(), xs.end(), r.values[0]) - xs.begin());
        const auto j = static_cast<double>(std::find(ys.begin(), ys.end(), r.values[1]) - ys.begin());
        double cx[] = {i, i + 1, i + 1, i}, cy[] = {j, j, j + 1, j + 1};
        if (r.status == "missing") continue;
        if (r.status == "FAILED") {  // a training sweep's training ended with an error: no numbers
          page.colour(kFault);
          page.fill_pattern(3);
          page.fill(cx, cy);
          page.fill_pattern(0);
          page.colour(kInk);
          page.text_scale(0.55);
          page.text(i + 0.5, j + 0.5 - 0.12, 1.0, 0.0, 0.5, "FAILED");
          continue;
        }
        const double v = r.*m.value;
        const double u = scale.shade(v);
        if (r.status == "FAULTED") {
          page.colour(kFault);
          page.fill_pattern(3);
          page.fill(cx, cy);
          page.fill_pattern(0);
        } else {
          page.ramp_colour(u);
          page.fill(cx, cy);
        }
        page.colour(r.status == "ok" && u > 0.55 ? kWhiteInk : kInk);
        page.text_scale(0.55);
        page.text(i + 0.5, j + 0.5 - 0.12, 1.0, 0.0, 0.5,
                  (r.status == "FAULTED" ? "FAULT " + cell_text(v) : cell_text(v)));
      }
      page.colour(kInk);
      page.text_scale(0.6);
      page.box("bc", 1.0, 0, "bc", 1.0, 0);
      for (std::size_t i = 0; i < xs.size(); ++i)
        page.side_text("b", 1.4, (static_cast<double>(i) + 0.5) / static_cast<double>(xs.size()), 0.5, xs[i]);
      for (std::size_t j = 0; j < ys.size(); ++j)
        page.side_text("lv", 0.6, (static_cast<double>(j) + 0.5) / static_cast<double>(ys.size()), 1.0,
                       ys[j]);
      page.text_scale(0.7);
      page.side_text("b", 3.0, 0.5, 0.5, plan.keys[0]);
      page.side_text("l", 5.0, 0.5, 0.5, plan.keys[1]);
      page.text_scale(0.8);
      page.side_text("t", 0.8, 0.5, 0.5, ctrls[c]);
    }
    const double bar_x =
        left + static_cast<double>(ctrls.size()) * pw + static_cast<double>(ctrls.size() - 1) * kGap + 30.0;
    colour_bar(page, scale, bar_x, W, kBottom, kBottom + ph, H);
  });
}

// One key: both metrics over it, a line per controller; a faulted point is a red cross.
void lines(const Plan& plan, const std::vector<Row>& rows, const fs::path& stem) {
  const auto xs_text = distinct(rows, 0);
  bool numeric = true;
  std::map<std::string, double> xval;
  for (std::size_t i = 0; i < xs_text.size(); ++i) {
    double v = 0.0;
    if (!parse_number(xs_text[i], v)) numeric = false;
    xval[xs_text[i]] = v;
  }
  if (!numeric)
    for (std::size_t i = 0; i < xs_text.size(); ++i) xval[xs_text[i]] = static_cast<double>(i);
  double xlo = std::numeric_limits<double>::infinity(), xhi = -xlo;
  for (const auto& [t, v] : xval) {
    xlo = std::min(xlo, v);
    xhi = std::max(xhi, v);
  }
  if (!(xhi > xlo)) {
    xlo -= 1.0;
    xhi += 1.0;
  }
  const auto& ctrls = plan.controllers;
  constexpr double kLeft = 110.0, kRight = 30.0, kTop = 100.0, kPanel = 300.0, kGapV = 90.0, kBottom = 70.0;
  const int width = 1000;
  const int height = static_cast<int>(kTop + 2 * kPanel + kGapV + kBottom);
  write_both(stem, width, height, ctrls.size(), [&](eval::Page& page, double W, double H) {
    page_title(page, H, "Sweep over " + plan.keys[0],
               "one line per controller; a red cross marks a faulted run; absent points were not run");
    for (std::size_t p = 0; p < std::size(kMetrics); ++p) {
      const Metric& m = kMetrics[p];
      const double top = kTop + static_cast<double>(p) * (kPanel + kGapV);
      page.viewport(kLeft / W, 1.0 - kRight / W, 1.0 - (top + kPanel) / H, 1.0 - top / H);
      double ylo = std::numeric_limits<double>::infinity(), yhi = -ylo;
      for (const auto& r : rows) {
        if (r.status == "missing" || r.status == "FAILED") continue;
        ylo = std::min(ylo, r.*m.value);
        yhi = std::max(yhi, r.*m.value);
      }
      if (!(ylo <= yhi)) ylo = 0.0, yhi = 1.0;
      const double pad = yhi > ylo ? 0.06 * (yhi - ylo) : 1.0;
      const double xpad = 0.03 * (xhi - xlo);
      page.window(xlo - xpad, xhi + xpad, std::max(0.0, ylo - pad), yhi + pad);
      page.grid_and_axes(numeric ? "bcnst" : "bc");
      if (!numeric)
        for (std::size_t i = 0; i < xs_text.size(); ++i)
          page.side_text("b", 1.4, (static_cast<double>(i) - xlo + xpad) / (xhi - xlo + 2 * xpad), 0.5,
                         xs_text[i]);
      page.text_scale(0.7);
      page.side_text("t", 0.8, 0.0, 0.0, m.title);
      page.side_text("b", 3.0, 0.5, 0.5, plan.keys[0]);
      for (std::size_t c = 0; c < ctrls.size(); ++c) {
        std::vector<std::pair<double, const Row*>> pts;
        for (const auto& r : rows)
          if (r.controller == ctrls[c] && r.status != "missing" && r.status != "FAILED")
            pts.emplace_back(xval[r.values[0]], &r);
        std::stable_sort(pts.begin(), pts.end(),
                         [](const auto& a, const auto& b) { return a.first < b.first; });
        std::vector<double> x, y;
        for (const auto& [xv, r] : pts) {
          x.push_back(xv);
          y.push_back(r->*m.value);
        }
        page.colour(kFirstSeries + static_cast<int>(c));
        page.pen_width(1.5);
        if (x.size() >= 2) page.line(x, y);
        page.text_scale(0.5);
        page.symbol_scale(0.9);
        if (!x.empty()) page.points(x, y, 4);
        page.colour(kFault);
        page.symbol_scale(1.6);
        for (const auto& [xv, r] : pts) {
          if (r->status != "FAULTED") continue;
          double fx[] = {xv}, fy[] = {r->*m.value};
          page.points(fx, fy, 5);
        }
        page.pen_width(1.0);
      }
      // Legend: the controllers' colours.
      std::vector<eval::Page::LegendEntry> legend;
      for (std::size_t c = 0; c < ctrls.size(); ++c)
        legend.push_back({ctrls[c], kFirstSeries + static_cast<int>(c), 1});
      page.text_scale(0.6);
      page.legend(legend, 1);
    }
  });
}

}  // namespace

HeatmapScale HeatmapScale::of(const std::vector<double>& values) {
  HeatmapScale s;
  double lo = std::numeric_limits<double>::infinity(), hi = -lo;
  for (const double v : values) {
    if (!std::isfinite(v)) continue;
    lo = std::min(lo, v);
    hi = std::max(hi, v);
  }
  if (!(lo <= hi)) return s;
  s.lo = lo;
  s.hi = hi > lo ? hi : lo + 1.0;
  s.log = lo > 0.0 && hi / lo > 10.0;
  return s;
}

double HeatmapScale::axis(double v) const {
  return log ? std::log10(std::max(v, lo)) : v;
}

double HeatmapScale::shade(double v) const {
  const double a = axis(lo), b = axis(hi);
  return b > a ? std::clamp((axis(v) - a) / (b - a), 0.0, 1.0) : 0.0;
}

std::vector<fs::path> write_sweep_figures(const Plan& plan, const std::vector<Row>& rows, const fs::path& dir,
                                          std::string& why) {
  std::vector<fs::path> out;
  if (rows.empty() || plan.controllers.empty()) {
    why = "nothing to draw";
    return out;
  }
  if (plan.keys.size() == 1) {
    out.push_back(dir / "lines");
    lines(plan, rows, out.back());
  } else if (plan.keys.size() == 2 && plan.kind == "grid") {
    for (const auto& m : kMetrics) {
      out.push_back(dir / (std::string("heatmap_") + m.stem));
      heatmap(plan, rows, m, out.back());
    }
  } else {
    why =
        "figures are drawn for a sweep over one key (lines) or a grid over two keys (heatmaps); this one "
        "has " +
        std::to_string(plan.keys.size()) + " " + plan.kind + " keys (the table has every value)";
  }
  return out;
}

}  // namespace aero2::sweep
