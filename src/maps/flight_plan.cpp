#include "maps/flight_plan.hpp"

#include <gdal_priv.h>
#include <ogrsf_frmts.h>

#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <memory>
#include <numeric>
#include <sstream>

#include "maps/mbtiles.hpp"

namespace orthonav::maps {

namespace {

std::string lower_ext(const std::string& path) {
  const auto dot = path.rfind('.');
  std::string e = dot == std::string::npos ? "" : path.substr(dot + 1);
  std::transform(e.begin(), e.end(), e.begin(), [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return e;
}

bool usable(double lat, double lon) {
  // Ground stations write 0,0 for items without a position (speed changes, jumps...).
  return std::isfinite(lat) && std::isfinite(lon) && std::abs(lat) <= 90 && std::abs(lon) <= 180 &&
         !(std::abs(lat) < 1e-9 && std::abs(lon) < 1e-9);
}

void read_qgc_plan(const std::string& path, const std::string& text, FlightPlan& plan) {
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(text);
  } catch (const nlohmann::json::parse_error& e) {
    throw MapError("flight plan '" + path + "': not valid JSON (" + e.what() + ")");
  }
  plan.format = "qgc-plan";
  const auto& mission = j.value("mission", nlohmann::json::object());
  if (mission.contains("plannedHomePosition")) {
    const auto& h = mission["plannedHomePosition"];
    if (h.is_array() && h.size() >= 2 && h[0].is_number() && h[1].is_number() && usable(h[0], h[1]))
      plan.waypoints.push_back({h[0].get<double>(), h[1].get<double>()});
  }
  const auto add = [&](const nlohmann::json& p) {
    if (p.is_array() && p.size() >= 2 && p[0].is_number() && p[1].is_number() && usable(p[0], p[1]))
      plan.waypoints.push_back({p[0].get<double>(), p[1].get<double>()});
  };
  for (const auto& item : mission.value("items", nlohmann::json::array())) {
    const std::string type = item.value("type", "");
    if (type == "SimpleItem") {
      const auto& params = item.value("params", nlohmann::json::array());
      if (params.size() >= 6 && params[4].is_number() && params[5].is_number() && usable(params[4], params[5]))
        plan.waypoints.push_back({params[4].get<double>(), params[5].get<double>()});
    } else if (type == "ComplexItem") {
      // Surveys and corridor scans carry their area as a polygon or polyline; landing patterns
      // their loiter and touchdown points.
      for (const char* key : {"polygon", "polyline"})
        if (item.contains(key))
          for (const auto& p : item[key]) add(p);
      for (const char* key : {"loiterCoordinate", "landCoordinate"})
        if (item.contains(key)) add(item[key]);
    }
  }
}

void read_wpl(const std::string& path, std::istream& in, FlightPlan& plan) {
  plan.format = "qgc-wpl";
  std::string line;
  int line_no = 0;
  while (std::getline(in, line)) {
    ++line_no;
    if (line_no == 1) continue;  // "QGC WPL 110"
    if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
    std::istringstream ss(line);
    std::vector<double> f;
    double v;
    while (ss >> v) f.push_back(v);
    if (f.size() < 12)
      throw MapError("flight plan '" + path + "' line " + std::to_string(line_no) +
                     ": expected 12 tab-separated fields (seq current frame command p1..p4 lat lon alt autocontinue)");
    if (usable(f[8], f[9])) plan.waypoints.push_back({f[8], f[9]});
  }
}

void read_csv(const std::string& path, std::istream& in, FlightPlan& plan) {
  plan.format = "csv";
  std::string line;
  int line_no = 0;
  while (std::getline(in, line)) {
    ++line_no;
    if (line.empty() || line[0] == '#') continue;
    std::replace(line.begin(), line.end(), ',', ' ');
    std::istringstream ss(line);
    double lat, lon;
    if (!(ss >> lat >> lon)) {
      if (plan.waypoints.empty()) continue;  // a header before the first point
      throw MapError("flight plan '" + path + "' line " + std::to_string(line_no) + ": expected lat_deg,lon_deg");
    }
    if (!usable(lat, lon))
      throw MapError("flight plan '" + path + "' line " + std::to_string(line_no) + ": lat/lon out of range");
    plan.waypoints.push_back({lat, lon});
  }
}

void add_geometry(const OGRGeometry* g, FlightPlan& plan) {
  if (!g) return;
  switch (wkbFlatten(g->getGeometryType())) {
    case wkbPoint: {
      const auto* p = g->toPoint();
      if (usable(p->getY(), p->getX())) plan.waypoints.push_back({p->getY(), p->getX()});
      break;
    }
    case wkbLineString: {
      const auto* l = g->toLineString();
      for (int i = 0; i < l->getNumPoints(); ++i)
        if (usable(l->getY(i), l->getX(i))) plan.waypoints.push_back({l->getY(i), l->getX(i)});
      break;
    }
    case wkbPolygon: add_geometry(g->toPolygon()->getExteriorRing(), plan); break;
    case wkbLinearRing: {
      const auto* l = static_cast<const OGRLinearRing*>(g);
      for (int i = 0; i < l->getNumPoints(); ++i)
        if (usable(l->getY(i), l->getX(i))) plan.waypoints.push_back({l->getY(i), l->getX(i)});
      break;
    }
    case wkbMultiPoint:
    case wkbMultiLineString:
    case wkbMultiPolygon:
    case wkbGeometryCollection: {
      const auto* c = g->toGeometryCollection();
      for (int i = 0; i < c->getNumGeometries(); ++i) add_geometry(c->getGeometryRef(i), plan);
      break;
    }
    default: break;
  }
}

void read_vector(const std::string& path, FlightPlan& plan) {
  GDALAllRegister();
  std::unique_ptr<GDALDataset> ds(
      static_cast<GDALDataset*>(GDALOpenEx(path.c_str(), GDAL_OF_VECTOR | GDAL_OF_READONLY, nullptr, nullptr, nullptr)));
  if (!ds) throw MapError("flight plan '" + path + "': GDAL cannot read it as KML/GPX (" + CPLGetLastErrorMsg() + ")");
  plan.format = lower_ext(path);
  OGRSpatialReference wgs84;
  wgs84.SetWellKnownGeogCS("WGS84");
  wgs84.SetAxisMappingStrategy(OAMS_TRADITIONAL_GIS_ORDER);
  // GPX files hold waypoints, routes and tracks as separate layers; a mission is its route or
  // track when it has one, else its waypoints.
  FlightPlan points, lines;
  for (auto* layer : ds->GetLayers()) {
    std::unique_ptr<OGRCoordinateTransformation> ct;
    if (const OGRSpatialReference* srs = layer->GetSpatialRef(); srs && !srs->IsSame(&wgs84))
      ct.reset(OGRCreateCoordinateTransformation(srs, &wgs84));
    const std::string name = layer->GetName();
    const bool is_points = name == "waypoints" || name == "route_points" || name == "track_points";
    for (auto& feature : *layer) {
      OGRGeometry* g = feature->GetGeometryRef();
      if (!g) continue;
      std::unique_ptr<OGRGeometry> copy(g->clone());
      if (ct) copy->transform(ct.get());
      if (name == "route_points" || name == "track_points") continue;  // the same points as routes/tracks
      add_geometry(copy.get(), is_points || wkbFlatten(g->getGeometryType()) == wkbPoint ? points : lines);
    }
  }
  plan.waypoints = lines.waypoints.empty() ? points.waypoints : lines.waypoints;
}

}  // namespace

FlightPlan read_flight_plan(const std::string& path) {
  FlightPlan plan;
  plan.path = path;
  const std::string ext = lower_ext(path);
  std::ifstream in(path, std::ios::binary);
  if (!in) throw MapError("flight plan '" + path + "': cannot open it; check the path");
  if (ext == "kml" || ext == "gpx" || ext == "kmz" || ext == "geojson") {
    read_vector(path, plan);
  } else {
    std::stringstream buf;
    buf << in.rdbuf();
    const std::string text = buf.str();
    const auto first = text.find_first_not_of(" \t\r\n");
    std::istringstream lines(text);
    if (first != std::string::npos && text[first] == '{') read_qgc_plan(path, text, plan);
    else if (text.rfind("QGC WPL", first == std::string::npos ? 0 : first) == first) read_wpl(path, lines, plan);
    else read_csv(path, lines, plan);
  }
  if (plan.waypoints.empty())
    throw MapError("flight plan '" + path + "' (" + plan.format + "): no waypoint with a position in it");
  return plan;
}

std::vector<geo::TileXY> corridor_tiles(const std::vector<geo::LatLon>& polyline, double buffer_m, int zoom) {
  if (zoom < 0 || zoom > 22) throw MapError("zoom " + std::to_string(zoom) + " is outside 0..22");
  double lat = 0;
  for (const auto& p : polyline) lat += p.lat_deg / static_cast<double>(polyline.size());
  const int n = 1 << zoom;
  const WebMercatorGrid grid({zoom}, {cv::Rect(0, 0, n, n)}, lat);
  std::vector<geo::TileXY> out;
  for (const TileKey& k : tiles_near_polyline(grid, 0, polyline, buffer_m)) out.push_back({k.x, k.y, zoom});
  return out;
}

CorridorPlan plan_corridor(const std::vector<geo::LatLon>& polyline, double buffer_m, const std::vector<int>& zooms,
                           double bytes_per_tile) {
  CorridorPlan plan;
  plan.buffer_m = buffer_m;
  for (size_t i = 0; i + 1 < polyline.size(); ++i) plan.route_length_m += geo::distance_m(polyline[i], polyline[i + 1]);
  for (const auto& p : polyline) plan.mean_lat_deg += p.lat_deg / static_cast<double>(polyline.size());
  for (int z : zooms) {
    CorridorZoom cz;
    cz.zoom = z;
    cz.tiles = corridor_tiles(polyline, buffer_m, z).size();
    cz.gsd_m = geo::ground_resolution_mpp(plan.mean_lat_deg, z);
    cz.bytes_expected = static_cast<double>(cz.tiles) * bytes_per_tile;
    const double tile_side_m = cz.gsd_m * geo::kTileSizePx;
    if (plan.area_km2 == 0.0 || z == 19) plan.area_km2 = static_cast<double>(cz.tiles) * tile_side_m * tile_side_m / 1e6;
    plan.zooms.push_back(cz);
  }
  return plan;
}

}  // namespace orthonav::maps
