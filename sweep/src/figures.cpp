#include "aero2/sweep/figures.hpp"

#include <plstream.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <limits>
#include <map>
#include <stdexcept>
#include <system_error>

namespace aero2::sweep {

namespace {

namespace fs = std::filesystem;

// The conventions of eval/src/plot.cpp: 96 dpi, text in absolute millimetres, Okabe–Ito colours per
// controller, cmap0 index 0 the white background and 1 the ink.
constexpr double kDpi = 96.0;
constexpr double kCharMm = 6.0;
constexpr std::uint32_t kPalette[] = {0x0072B2, 0xD55E00, 0x009E73, 0xCC79A7, 0xE69F00, 0x56B4E9, 0x000000};
constexpr int kBackground = 0;
constexpr int kInk = 1;
constexpr int kGrid = 2;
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

void install_colours(plstream& pls, std::size_t series) {
  pls.scmap0n(kFirstSeries + static_cast<int>(series));
  pls.scol0(kBackground, 255, 255, 255);
  pls.scol0(kInk, 0, 0, 0);
  pls.scol0(kGrid, 0xd8, 0xd8, 0xd8);
  pls.scol0(kFault, 0xc0, 0x00, 0x00);
  pls.scol0(kWhiteInk, 255, 255, 255);
  for (std::size_t i = 0; i < series; ++i) {
    const std::uint32_t c = kPalette[i % std::size(kPalette)];
    pls.scol0(kFirstSeries + static_cast<int>(i), static_cast<int>((c >> 16) & 0xff),
              static_cast<int>((c >> 8) & 0xff), static_cast<int>(c & 0xff));
  }
  // cmap1 for the heatmaps: a light-to-dark blue ramp (low error light), readable in greyscale.
  PLFLT pos[] = {0.0, 0.5, 1.0};
  PLFLT r[] = {0.97, 0.42, 0.03};
  PLFLT g[] = {0.98, 0.68, 0.19};
  PLFLT b[] = {0.90, 0.84, 0.42};
  pls.scmap1n(256);
  pls.scmap1l(true, 3, pos, r, g, b, nullptr);
}

// PLplot exits the process when it cannot open its output, so the path is checked first (as plot.cpp does).
void check_writable(const fs::path& path) {
  std::ofstream probe(path, std::ios::binary | std::ios::trunc);
  if (!probe) throw std::runtime_error(path.string() + ": cannot open for writing");
}

template <class Draw>
void write_both(const fs::path& stem, int width, int height, std::size_t series, Draw draw) {
  for (const auto& [device, ext] : {std::pair{"pngcairo", ".png"}, std::pair{"svg", ".svg"}}) {
    fs::path path = stem;
    path += ext;
    check_writable(path);
    {
      plstream pls;
      pls.sdev(device);
      pls.sfnam(path.c_str());
      pls.spage(kDpi, kDpi, width, height, 0, 0);
      install_colours(pls, series);
      pls.init();
      pls.adv(0);
      pls.smaj(2.5, 1.0);
      pls.smin(1.2, 1.0);
      pls.schr(kCharMm, 1.0);
      draw(pls, static_cast<double>(width), static_cast<double>(height));
      pls.eop();
    }
    std::error_code ec;
    if (fs::file_size(path, ec) == 0 || ec) {
      fs::remove(path, ec);
      throw std::runtime_error(path.string() + ": PLplot wrote nothing (" + device + " driver)");
    }
  }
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

void page_title(plstream& pls, double H, const std::string& title, const std::string& subtitle) {
  pls.vpor(0.0, 1.0, 0.0, 1.0);
  pls.wind(0.0, 1.0, 0.0, 1.0);
  pls.col0(kInk);
  pls.schr(kCharMm, 0.95);
  pls.ptex(0.5, 1.0 - 30.0 / H, 1.0, 0.0, 0.5, title.c_str());
  pls.schr(kCharMm, 0.65);
  pls.ptex(0.5, 1.0 - 56.0 / H, 1.0, 0.0, 0.5, subtitle.c_str());
}

HeatmapScale colour_scale(const std::vector<Row>& rows, const Metric& m) {
  std::vector<double> values;
  for (const auto& r : rows)
    if (r.status == "ok") values.push_back(r.*m.value);
  return HeatmapScale::of(values);
}

// The colour bar right of the panels: the ramp and its numbers, from the same scale as the cells.
void colour_bar(plstream& pls, const HeatmapScale& scale, double x0, double W, double y0, double y1,
                double H) {
  constexpr double kBarPx = 22.0;
  pls.vpor(x0 / W, (x0 + kBarPx) / W, y0 / H, y1 / H);
  const double a = scale.axis(scale.lo), b = scale.axis(scale.hi);
  pls.wind(0.0, 1.0, a, b);
  constexpr int kSteps = 64;
  for (int k = 0; k < kSteps; ++k) {
    const double f0 = static_cast<double>(k) / kSteps, f1 = static_cast<double>(k + 1) / kSteps;
    PLFLT cx[] = {0.0, 1.0, 1.0, 0.0},
          cy[] = {a + f0 * (b - a), a + f0 * (b - a), a + f1 * (b - a), a + f1 * (b - a)};
    pls.col1((f0 + f1) / 2.0);
    pls.fill(4, cx, cy);
  }
  pls.col0(kInk);
  pls.schr(kCharMm, 0.55);
  pls.box("bc", 0.0, 0, scale.log ? "bcmstvl" : "bcmstv", 0.0, 0);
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
  write_both(stem, width, height, ctrls.size(), [&](plstream& pls, double W, double H) {
    page_title(pls, H, m.title,
               std::string("one colour scale for every panel") + (scale.log ? " (logarithmic)" : "") +
                   ", light: low; hatched FAULT: the run faulted; blank: not run");
    for (std::size_t c = 0; c < ctrls.size(); ++c) {
      const double x0 = left + static_cast<double>(c) * (pw + kGap);
      pls.vpor(x0 / W, (x0 + pw) / W, kBottom / H, (kBottom + ph) / H);
      pls.wind(0.0, static_cast<double>(xs.size()), 0.0, static_cast<double>(ys.size()));
      for (const auto& r : rows) {
        if (r.controller != ctrls[c]) continue;
        const auto i = static_cast<double>(std::find(xs.begin(), xs.end(), r.values[0]) - xs.begin());
        const auto j = static_cast<double>(std::find(ys.begin(), ys.end(), r.values[1]) - ys.begin());
        PLFLT cx[] = {i, i + 1, i + 1, i}, cy[] = {j, j, j + 1, j + 1};
        if (r.status == "missing") continue;
        if (r.status == "FAILED") {  // a training sweep's training ended with an error: no numbers
          pls.col0(kFault);
          pls.psty(3);
          pls.fill(4, cx, cy);
          pls.psty(0);
          pls.col0(kInk);
          pls.schr(kCharMm, 0.55);
          pls.ptex(i + 0.5, j + 0.5 - 0.12, 1.0, 0.0, 0.5, "FAILED");
          continue;
        }
        const double v = r.*m.value;
        const double u = scale.shade(v);
        if (r.status == "FAULTED") {
          pls.col0(kFault);
          pls.psty(3);
          pls.fill(4, cx, cy);
          pls.psty(0);
        } else {
          pls.col1(u);
          pls.fill(4, cx, cy);
        }
        pls.col0(r.status == "ok" && u > 0.55 ? kWhiteInk : kInk);
        pls.schr(kCharMm, 0.55);
        pls.ptex(i + 0.5, j + 0.5 - 0.12, 1.0, 0.0, 0.5,
                 (r.status == "FAULTED" ? "FAULT " + cell_text(v) : cell_text(v)).c_str());
      }
      pls.col0(kInk);
      pls.schr(kCharMm, 0.6);
      pls.box("bc", 1.0, 0, "bc", 1.0, 0);
      for (std::size_t i = 0; i < xs.size(); ++i)
        pls.mtex("b", 1.4, (static_cast<double>(i) + 0.5) / static_cast<double>(xs.size()), 0.5,
                 xs[i].c_str());
      for (std::size_t j = 0; j < ys.size(); ++j)
        pls.mtex("lv", 0.6, (static_cast<double>(j) + 0.5) / static_cast<double>(ys.size()), 1.0,
                 ys[j].c_str());
      pls.schr(kCharMm, 0.7);
      pls.mtex("b", 3.0, 0.5, 0.5, plan.keys[0].c_str());
      pls.mtex("l", 5.0, 0.5, 0.5, plan.keys[1].c_str());
      pls.schr(kCharMm, 0.8);
      pls.mtex("t", 0.8, 0.5, 0.5, ctrls[c].c_str());
    }
    const double bar_x =
        left + static_cast<double>(ctrls.size()) * pw + static_cast<double>(ctrls.size() - 1) * kGap + 30.0;
    colour_bar(pls, scale, bar_x, W, kBottom, kBottom + ph, H);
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
  write_both(stem, width, height, ctrls.size(), [&](plstream& pls, double W, double H) {
    page_title(pls, H, "Sweep over " + plan.keys[0],
               "one line per controller; a red cross marks a faulted run; absent points were not run");
    for (std::size_t p = 0; p < std::size(kMetrics); ++p) {
      const Metric& m = kMetrics[p];
      const double top = kTop + static_cast<double>(p) * (kPanel + kGapV);
      pls.vpor(kLeft / W, 1.0 - kRight / W, 1.0 - (top + kPanel) / H, 1.0 - top / H);
      double ylo = std::numeric_limits<double>::infinity(), yhi = -ylo;
      for (const auto& r : rows) {
        if (r.status == "missing" || r.status == "FAILED") continue;
        ylo = std::min(ylo, r.*m.value);
        yhi = std::max(yhi, r.*m.value);
      }
      if (!(ylo <= yhi)) ylo = 0.0, yhi = 1.0;
      const double pad = yhi > ylo ? 0.06 * (yhi - ylo) : 1.0;
      const double xpad = 0.03 * (xhi - xlo);
      pls.wind(xlo - xpad, xhi + xpad, std::max(0.0, ylo - pad), yhi + pad);
      pls.col0(kGrid);
      pls.width(0.5);
      pls.box("g", 0.0, 0, "g", 0.0, 0);
      pls.col0(kInk);
      pls.width(1.0);
      pls.schr(kCharMm, 0.65);
      pls.box(numeric ? "bcnst" : "bc", 0.0, 0, "bcnstv", 0.0, 0);
      if (!numeric)
        for (std::size_t i = 0; i < xs_text.size(); ++i)
          pls.mtex("b", 1.4, (static_cast<double>(i) - xlo + xpad) / (xhi - xlo + 2 * xpad), 0.5,
                   xs_text[i].c_str());
      pls.schr(kCharMm, 0.7);
      pls.mtex("t", 0.8, 0.0, 0.0, m.title);
      pls.mtex("b", 3.0, 0.5, 0.5, plan.keys[0].c_str());
      for (std::size_t c = 0; c < ctrls.size(); ++c) {
        std::vector<std::pair<double, const Row*>> pts;
        for (const auto& r : rows)
          if (r.controller == ctrls[c] && r.status != "missing" && r.status != "FAILED")
            pts.emplace_back(xval[r.values[0]], &r);
        std::stable_sort(pts.begin(), pts.end(),
                         [](const auto& a, const auto& b) { return a.first < b.first; });
        std::vector<PLFLT> x, y;
        for (const auto& [xv, r] : pts) {
          x.push_back(xv);
          y.push_back(r->*m.value);
        }
        pls.col0(kFirstSeries + static_cast<int>(c));
        pls.width(1.5);
        if (x.size() >= 2) pls.line(static_cast<PLINT>(x.size()), x.data(), y.data());
        pls.schr(kCharMm, 0.5);
        pls.ssym(0.0, 0.9);
        if (!x.empty()) pls.poin(static_cast<PLINT>(x.size()), x.data(), y.data(), 4);
        pls.col0(kFault);
        pls.ssym(0.0, 1.6);
        for (const auto& [xv, r] : pts) {
          if (r->status != "FAULTED") continue;
          PLFLT fx[] = {xv}, fy[] = {r->*m.value};
          pls.poin(1, fx, fy, 5);
        }
        pls.width(1.0);
      }
      // Legend: the controllers' colours.
      std::vector<PLINT> opt(ctrls.size(), PL_LEGEND_LINE), text_col(ctrls.size(), kInk), line_col,
          line_sty(ctrls.size(), 1);
      std::vector<PLFLT> line_w(ctrls.size(), 2.0);
      std::vector<const char*> text;
      for (std::size_t c = 0; c < ctrls.size(); ++c) {
        line_col.push_back(kFirstSeries + static_cast<int>(c));
        text.push_back(ctrls[c].c_str());
      }
      PLFLT lw = 0.0, lh = 0.0;
      pls.schr(kCharMm, 0.6);
      pls.legend(&lw, &lh, PL_LEGEND_BACKGROUND | PL_LEGEND_BOUNDING_BOX,
                 PL_POSITION_TOP | PL_POSITION_RIGHT | PL_POSITION_INSIDE, 0.01, 0.02, 0.05, kBackground,
                 kGrid, 1, 0, 1, static_cast<PLINT>(ctrls.size()), opt.data(), 0.6, 0.75, 1.6, 0.0,
                 text_col.data(), text.data(), nullptr, nullptr, nullptr, nullptr, line_col.data(),
                 line_sty.data(), line_w.data(), nullptr, nullptr, nullptr, nullptr);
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
