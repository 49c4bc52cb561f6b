// The concrete frame sources (internal to the camera module; use make_frame_source).
#pragma once

#include <memory>
#include <string>

#include "camera/frame_source.hpp"

namespace orthonav::camera {

std::unique_ptr<FrameSource> make_v4l2_source(const std::string& arg, const SourceOptions& o);
std::unique_ptr<FrameSource> make_gst_source(const std::string& pipeline, const SourceOptions& o);
std::unique_ptr<FrameSource> make_dataset_source(const std::string& dir, const SourceOptions& o);
std::unique_ptr<FrameSource> make_render_source(const std::string& arg, const SourceOptions& o);

}  // namespace orthonav::camera
