# Benchmarks print figures on demand; they are never part of the test run.
find_package(benchmark REQUIRED)
pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)
file(GLOB bench_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/bench_*.cpp)
foreach(src ${bench_sources})
  get_filename_component(name ${src} NAME_WE)
  add_executable(${name} ${src})
  target_link_libraries(${name} PRIVATE orthonav_service orthonav_fc orthonav_link orthonav_mavlink orthonav_vision orthonav_pipeline orthonav_replay orthonav_sim orthonav_score orthonav_dataset
    orthonav_estimation orthonav_tilefetch orthonav_maps orthonav_geo PkgConfig::HTTPLIB benchmark::benchmark orthonav_warnings)
  target_compile_definitions(${name} PRIVATE ORTHONAV_SHARED_DIR="${PROJECT_SOURCE_DIR}/../shared"
    ORTHONAV_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
endforeach()
