# orthonav.yaml: the options of `orthonav run`, one `name: value` per line (the long option name
# without its dashes; hyphens or underscores). The command line wins over this file. A mistake
# stops the service with FILE:LINE:COLUMN and what to change; `orthonav doctor --config FILE`
# checks the whole set-up before a flight. Installed as /etc/orthonav/orthonav.yaml.

# --- autopilot link (ArduPilot: SERIALn_PROTOCOL=2, SERIALn_BAUD=921, GPS2_TYPE=14 or GPS1_TYPE=14)
fc: serial:/dev/ttyTHS1:921600       # or tcp://127.0.0.1:5760 (SITL), udp://0.0.0.0:14550
gps-id: 1                            # zero-based GPS instance whose GPSn_TYPE is 14 (1 = GPS2)
gps-rate-hz: 10                      # GPS_INPUT rate, 5-10 Hz
compid: 191                          # MAV_COMP_ID_ONBOARD_COMPUTER
autopilot-timeout-s: 3
# signing-passphrase: "change me"    # MAVLink 2 signing, as set in Mission Planner
# accept-unsigned: false

# --- start position when the autopilot has no GPS fix (normally it has one on the ground)
# init: 46.7962,10.2286,1650          # LAT,LON,ALT_MSL
# init-sigma-m: 10

# --- nav camera and map
camera: v4l2:/dev/video0
camera-config: /etc/orthonav/camera.yaml   # intrinsics, mounting, latency (src/camera/camera_config.hpp)
# sensors: /etc/orthonav/sensors.yaml     # the IMU/AHRS/baro datasheet the filter assumes (data/sensors/mems_default.yaml)
map: /var/lib/orthonav/mission.mbtiles      # `orthonav maps fetch` / `maps import`
# plan: /var/lib/orthonav/mission.plan      # corridor preloaded into RAM (default: the store's own)
preload-buffer-m: 2000
preload-min-gsd-m: 1.0
map-cache-mb: 256
# dem: /var/lib/orthonav/dem.tif            # terrain heights; else flat ground-elevation-m
ground-elevation-m: 0

# --- resilience
state-file: /var/lib/orthonav/state.json   # restart recovery (saved once a second)
state-max-age-s: 600
failsafe-after-s: 10                        # no valid estimate this long: GPS_INPUT withheld
thermal-source: sysfs:/sys/class/thermal   # S4 policy; on a Jetson also tegrastats (or none)

# --- local HTTP API (/status, /metrics, /hint, /localize, /openapi.json)
api-bind: 127.0.0.1                         # another address needs api-token
api-port: 8000
# api-token: "long random string"
# ai-camera-config: /etc/orthonav/ai_camera.yaml

# --- logging
status-every-s: 10
# tlog: /var/log/orthonav/link.tlog
# record: /var/lib/orthonav/recordings/latest
