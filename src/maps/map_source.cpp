// The map's stated accuracy, read from a store's metadata or a raster's: a number an operator typed,
// so anything but a plausible distance is refused with what to fix.
#include "maps/map_source.hpp"

#include <charconv>
#include <cmath>

namespace orthonav::maps {

double parse_accuracy_ce90_m(const std::string& text, const std::string& where) {
  double v = 0.0;
  const char* end = text.data() + text.size();
  const auto [ptr, ec] = std::from_chars(text.data(), end, v);
  if (ec != std::errc() || ptr != end || !std::isfinite(v) || !(v > 0.0) || !(v < 1000.0)) {
    throw MapError(where + ": stated accuracy '" + text +
                   "' is not a CE90 in metres between 0 and 1000; set it with `orthonav maps import|fetch "
                   "--accuracy-ce90-m` (or remove it: the default reference sigma is used then)");
  }
  return v;
}

}  // namespace orthonav::maps
