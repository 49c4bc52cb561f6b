# One GoogleTest binary per test file (tests/test_*.cpp), each linked against all libraries;
# ctest runs them with a per-test label for the module.
find_package(GTest REQUIRED)
find_package(SQLite3 REQUIRED)
pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)
include(GoogleTest)
file(GLOB test_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/test_*.cpp)
foreach(src ${test_sources})
  get_filename_component(name ${src} NAME_WE)
  add_executable(${name} ${src})
  add_dependencies(${name} orthonav)  # CLI tests run the real executable
  target_link_libraries(${name} PRIVATE orthonav_autopilot_sim orthonav_camera orthonav_service orthonav_fc orthonav_link orthonav_mavlink orthonav_vision orthonav_pipeline orthonav_replay orthonav_sim orthonav_score orthonav_dataset
    orthonav_estimation orthonav_api orthonav_localize orthonav_config orthonav_tilefetch orthonav_maps orthonav_geo GDAL::GDAL SQLite::SQLite3 PkgConfig::HTTPLIB nlohmann_json::nlohmann_json GTest::gtest_main orthonav_warnings)
  target_compile_definitions(${name} PRIVATE
    ORTHONAV_SHARED_DIR="${PROJECT_SOURCE_DIR}/../shared"
    ORTHONAV_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    ORTHONAV_CLI="$<TARGET_FILE:orthonav>")
  gtest_discover_tests(${name} TEST_PREFIX "${name}." DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)
endforeach()

# MAVLink parser under libFuzzer + ASan + UBSan for a bounded time (skipped when clang is missing).
add_test(NAME fuzz_mavlink_parser COMMAND bash ${PROJECT_SOURCE_DIR}/scripts/fuzz.sh 60 ${CMAKE_BINARY_DIR}/fuzz)
set_tests_properties(fuzz_mavlink_parser PROPERTIES TIMEOUT 900 SKIP_RETURN_CODE 77 LABELS fuzz)

# The HTTP API's request handler under libFuzzer + ASan + UBSan (skipped when clang is missing).
add_test(NAME fuzz_http_api COMMAND bash ${PROJECT_SOURCE_DIR}/scripts/fuzz_api.sh 30 ${CMAKE_BINARY_DIR}/fuzz)
set_tests_properties(fuzz_http_api PROPERTIES TIMEOUT 600 SKIP_RETURN_CODE 77 LABELS fuzz)
