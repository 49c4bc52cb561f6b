# Sourced by the flight scripts (vision_flights.sh, world_flights.sh, eval_flights.sh): the repository
# root, the shared imagery and DEMs, the orthonav binary (ORTHONAV_BIN: another build, for before/after
# figures) and OUT (the first argument, or the default given). Call: flight_setup NAME DEFAULT_OUT "$@";
# the remaining arguments are left in ARGS.
flight_setup() {
  local name=$1 default_out=$2
  shift 2
  cd "$(dirname "${BASH_SOURCE[0]}")/.."
  ROOT=$(pwd)
  DATA=${ORTHONAV_SHARED_DIR:-$ROOT/../shared}/data
  OUT=${1:-$default_out}
  shift || true
  ARGS=("$@")
  BIN=${ORTHONAV_BIN:-$ROOT/build/bin/orthonav}
  [ -x "$BIN" ] || bash scripts/build.sh
  [ -d "$DATA" ] || { echo "$name: $DATA not found (the shared data folder beside the repository)" >&2; exit 2; }
  mkdir -p "$OUT"
  NAIP=$DATA/naip_nd_2009_2020_4dates/m_4709963_se_14_1
  FTAN20=$DATA/swissimage_ftan/full_0p20m/mosaic_0p20m.vrt
  FTAN41=$DATA/swissimage_ftan/half_0p41m/mosaic_0p41m.vrt
  FTAN_DEM=$DATA/srtm_graubuenden/ftan_srtm3.tif
  LANDQ=$DATA/swissimage_landquart/full_0p41m/mosaic_0p41m.vrt
  LANDQ_DEM=$DATA/srtm_graubuenden/landquart_srtm3.tif
  BANEPA=$DATA/openaerialmap_banepa/half_0p26m/mosaic_0p26m.vrt
}
