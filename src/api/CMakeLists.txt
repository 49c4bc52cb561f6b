pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)
add_library(orthonav_api api.cpp http_api.cpp)
target_include_directories(orthonav_api PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(orthonav_api PUBLIC nlohmann_json::nlohmann_json PRIVATE PkgConfig::HTTPLIB orthonav_warnings)
