# One GoogleTest binary per test file (tests/test_*.cpp), each linked against all libraries;
# ctest runs them with a per-test label for the module.
find_package(GTest REQUIRED)
include(GoogleTest)
file(GLOB test_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/test_*.cpp)
foreach(src ${test_sources})
  get_filename_component(name ${src} NAME_WE)
  add_executable(${name} ${src})
  target_link_libraries(${name} PRIVATE orthonav_replay orthonav_sim orthonav_score orthonav_dataset
    orthonav_estimation orthonav_maps orthonav_geo GTest::gtest_main orthonav_warnings)
  target_compile_definitions(${name} PRIVATE
    ORTHONAV_SHARED_DIR="${PROJECT_SOURCE_DIR}/../shared"
    ORTHONAV_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    ORTHONAV_CLI="$<TARGET_FILE:orthonav>")
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)
endforeach()
