// web_assets.hpp: the dashboard page and its script, compiled into the
// binary from dashboard/web/ (dashboard/embed_assets.cmake writes the definition),
// so the program needs no install folder besides Debian's three.js.
#pragma once
#include <optional>
#include <string_view>

namespace isostream::dashboard {

// "index.html", "dashboard.js"; nullopt for any other name.
std::optional<std::string_view> web_asset(std::string_view name);

}  // namespace isostream::dashboard
