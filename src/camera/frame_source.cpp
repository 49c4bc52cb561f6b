#include "camera/frame_source.hpp"

#include <stdexcept>

#include "camera/sources.hpp"

namespace orthonav::camera {

std::unique_ptr<FrameSource> make_frame_source(const std::string& spec, const SourceOptions& options) {
  if (!options.clock) throw std::invalid_argument("camera source needs a clock");
  auto rest = [&](std::size_t n) { return spec.substr(n); };
  if (spec.starts_with("v4l2:")) return make_v4l2_source(rest(5), options);
  if (spec.starts_with("gst:")) return make_gst_source(rest(4), options);
  if (spec.starts_with("dataset:")) return make_dataset_source(rest(8), options);
  if (spec.starts_with("render:")) return make_render_source(rest(7), options);
  throw std::invalid_argument("camera '" + spec +
                              "': expected v4l2:/dev/videoN[:WxH[@FPS]], gst:PIPELINE (ending in appsink), "
                              "dataset:DIR or render:IMAGERY[,season=S][,change=C][,misreg=M][,offset=O][,mount=R/P/Y][,seed=N]");
}

}  // namespace orthonav::camera
