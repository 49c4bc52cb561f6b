// The bundled orthophoto imported into an MBTiles store once for all test processes (ctest runs each
// test in its own process; the import takes seconds). Header-only; test code, not product code.
#pragma once

#include <unistd.h>

#include <filesystem>
#include <string>

#include "maps/mbtiles.hpp"
#include "maps/tile_import.hpp"

namespace orthonav::maps::mtest {

inline const std::string kFtan = std::string(ORTHONAV_SOURCE_DIR) + "/data/swissimage_ftan/ftan_0p41m.tif";

// z18 tiles with overviews down to min_zoom, keyed by the source's modification time; built into a
// private file and renamed into place, so concurrent tests never see half a store.
inline std::string cached_ftan_store(int min_zoom) {
  namespace fs = std::filesystem;
  const auto stamp = fs::last_write_time(kFtan).time_since_epoch().count();
  const fs::path dir = fs::temp_directory_path() / "orthonav_test_cache";
  fs::create_directories(dir);
  const fs::path p = dir / ("ftan_z18_to_z" + std::to_string(min_zoom) + "_" + std::to_string(stamp) + ".mbtiles");
  if (fs::exists(p)) return p.string();
  const fs::path tmp = dir / (p.filename().string() + "." + std::to_string(::getpid()) + ".tmp");
  {
    MbtilesStore store(tmp.string(), MbtilesStore::Mode::kReadWrite);
    ImportOptions o;
    o.zoom = 18;
    o.min_zoom = min_zoom;
    o.capture_date = "2021-07-01";
    import_raster(kFtan, store, o);
    write_standard_metadata(store, "ftan", "(c) swisstopo", "test");
  }
  fs::rename(tmp, p);
  return p.string();
}

}  // namespace orthonav::maps::mtest
