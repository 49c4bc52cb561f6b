add_library(orthonav_sim simulator.cpp)
target_include_directories(orthonav_sim PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(orthonav_sim PUBLIC orthonav_dataset orthonav_maps orthonav_geo PRIVATE orthonav_warnings)
