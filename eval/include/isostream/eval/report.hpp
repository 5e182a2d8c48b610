// report.hpp: the Markdown report (our tables beside the paper's), the SVG
// sweep plots, and the comparison pictures.
#pragma once
#include <string>

#include "isostream/eval/experiments.hpp"

namespace isostream::eval {

// A line plot of metric "rms" against the numeric part of `param` for each
// method of one (experiment, dataset); returns SVG text.
std::string sweep_svg(const Results& r, const std::string& experiment, const std::string& dataset,
                      const std::string& title, const std::string& xlabel);
// The same for any metric and list of methods.
std::string sweep_svg(const Results& r, const std::string& experiment, const std::string& dataset,
                      const std::string& title, const std::string& xlabel, const std::vector<std::string>& methods,
                      const std::string& metric, const std::string& ylabel);

// A number for the report's tables: `precision` significant digits, "–" for NaN.
std::string format_number(double v, int precision);

std::string markdown_report(const Results& r, const EvalConfig& cfg, double seconds);

// Renders the estimator comparison and error maps for one volume/isovalue
// into out_dir/img; returns the file names written.
std::vector<std::string> render_pictures(const Grid& g, float iso, const std::string& label, const std::string& out_dir);
std::vector<std::string> render_undefined_picture(const Grid& g8, float iso, const std::string& out_dir);

}  // namespace isostream::eval
