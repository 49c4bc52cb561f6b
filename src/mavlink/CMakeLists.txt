# Pure MAVLink codec. The message tables and typed structs are generated at build time from the
# official XML definitions (definitions/, a copy of the MAVLink project's message_definitions).
find_package(Python3 REQUIRED COMPONENTS Interpreter)
find_package(OpenSSL REQUIRED)

set(ORTHONAV_MAVLINK_XML_DIR ${CMAKE_CURRENT_SOURCE_DIR}/definitions CACHE PATH "MAVLink XML definitions")
set(mavlink_typed HEARTBEAT SYS_STATUS SYSTEM_TIME TIMESYNC ATTITUDE HIGHRES_IMU RAW_IMU SCALED_IMU SCALED_IMU2
  SCALED_IMU3 SCALED_PRESSURE VFR_HUD GLOBAL_POSITION_INT GPS_RAW_INT GPS_INPUT NAMED_VALUE_FLOAT STATUSTEXT
  COMMAND_LONG COMMAND_ACK REQUEST_DATA_STREAM PARAM_SET PARAM_VALUE PARAM_REQUEST_READ EKF_STATUS_REPORT SIM_STATE SIMSTATE)
set(mavlink_enums MAV_CMD MAV_RESULT MAV_SEVERITY MAV_TYPE MAV_AUTOPILOT MAV_STATE MAV_COMPONENT MAV_DATA_STREAM
  GPS_FIX_TYPE GPS_INPUT_IGNORE_FLAGS MAV_PARAM_TYPE MAV_MODE_FLAG EKF_STATUS_FLAGS)
list(JOIN mavlink_typed "," mavlink_typed_csv)
list(JOIN mavlink_enums "," mavlink_enums_csv)

set(gen_dir ${CMAKE_CURRENT_BINARY_DIR}/generated)
file(GLOB mavlink_xml CONFIGURE_DEPENDS ${ORTHONAV_MAVLINK_XML_DIR}/*.xml)
add_custom_command(
  OUTPUT ${gen_dir}/mavlink/generated_table.cpp ${gen_dir}/mavlink/messages.hpp
  COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/gen_mavlink.py --xml-dir ${ORTHONAV_MAVLINK_XML_DIR}
    --dialect ardupilotmega.xml --out-dir ${gen_dir} --typed ${mavlink_typed_csv} --enums ${mavlink_enums_csv}
  DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/gen_mavlink.py ${mavlink_xml}
  COMMENT "Generating MAVLink tables from the XML definitions"
  VERBATIM)

add_library(orthonav_mavlink frame.cpp parser.cpp signing.cpp json_codec.cpp tlog_reader.cpp
  ${gen_dir}/mavlink/generated_table.cpp ${gen_dir}/mavlink/messages.hpp)
target_include_directories(orthonav_mavlink PUBLIC ${PROJECT_SOURCE_DIR}/src ${gen_dir})
target_link_libraries(orthonav_mavlink PUBLIC nlohmann_json::nlohmann_json PRIVATE OpenSSL::Crypto orthonav_warnings)
