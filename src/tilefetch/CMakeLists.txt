find_package(CURL REQUIRED)
add_library(orthonav_tilefetch tile_source.cpp tile_fetcher.cpp)
target_include_directories(orthonav_tilefetch PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(orthonav_tilefetch PUBLIC orthonav_maps PRIVATE CURL::libcurl yaml-cpp nlohmann_json::nlohmann_json
  spdlog::spdlog orthonav_warnings)
target_compile_definitions(orthonav_tilefetch PRIVATE ORTHONAV_VERSION="${PROJECT_VERSION}")
