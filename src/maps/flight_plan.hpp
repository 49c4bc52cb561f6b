// Flight plans in the formats ground stations write (QGroundControl .plan, QGC WPL 110, KML, GPX,
// a lat_deg,lon_deg CSV) read as one polyline, and the imagery corridor around it: which web
// tiles cover it at each zoom, how many bytes that is, what ground resolution it gives.
#pragma once

#include <string>
#include <vector>

#include "geo/web_mercator.hpp"
#include "maps/map_source.hpp"

namespace orthonav::maps {

struct FlightPlan {
  std::string path;
  std::string format;  // "qgc-plan", "qgc-wpl", "kml", "gpx", "csv", ...
  std::vector<geo::LatLon> waypoints;
};

// Throws MapError naming the file (and line, for text formats) and what to fix.
FlightPlan read_flight_plan(const std::string& path);

struct CorridorZoom {
  int zoom = 0;
  size_t tiles = 0;
  double gsd_m = 0.0;           // ground resolution at the corridor's mean latitude
  double bytes_expected = 0.0;  // tiles x the assumed mean tile size
};

struct CorridorPlan {
  double route_length_m = 0.0;
  double buffer_m = 0.0;
  double area_km2 = 0.0;  // ground area of the zoom-19 tiles that cover it (what is actually fetched)
  double mean_lat_deg = 0.0;
  std::vector<CorridorZoom> zooms;
};

// Web tiles at `zoom` within buffer_m of the polyline.
std::vector<geo::TileXY> corridor_tiles(const std::vector<geo::LatLon>& polyline, double buffer_m, int zoom);
CorridorPlan plan_corridor(const std::vector<geo::LatLon>& polyline, double buffer_m, const std::vector<int>& zooms,
                           double bytes_per_tile);

}  // namespace orthonav::maps
