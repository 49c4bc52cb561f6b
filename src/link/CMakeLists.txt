# Transports to the flight controller (serial, UDP, TCP), the self-reconnecting link and the tlog writer.
find_package(Threads REQUIRED)
add_library(orthonav_link fd_util.cpp stream_transport.cpp serial_transport.cpp udp_transport.cpp tcp_transport.cpp connection.cpp
  link.cpp tlog_writer.cpp)
target_include_directories(orthonav_link PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/..)
target_link_libraries(orthonav_link PUBLIC Threads::Threads PRIVATE spdlog::spdlog orthonav_warnings)
