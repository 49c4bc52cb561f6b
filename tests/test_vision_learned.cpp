// The learned-matcher backend against its model I/O contract (docs/learned_matcher.md). No trained
// model ships offline, so the test writes tiny ONNX models itself (protobuf encoded by hand): a fixed
// gradient "descriptor" network at stride 1 and 2. That exercises loading, padding, the output
// contract, upsampling and the shared pipeline end to end; it says nothing about a real model's
// cross-season accuracy, which must be measured with the model.
#include <gtest/gtest.h>

#include <unistd.h>

#include <cctype>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <random>

#include "maps/geo_raster.hpp"
#include "vision/learned_matcher.hpp"
#include "vision_test_support.hpp"

using namespace orthonav;
using namespace orthonav::vision;

namespace {

// Minimal protobuf writer: enough for an ONNX ModelProto.
struct Pb {
  std::string b;
  void varint(std::uint64_t v) {
    while (v >= 0x80) {
      b.push_back(char(v | 0x80));
      v >>= 7;
    }
    b.push_back(char(v));
  }
  void key(int field, int wire) { varint((std::uint64_t(field) << 3) | std::uint64_t(wire)); }
  Pb& i64(int field, std::int64_t v) {
    key(field, 0);
    varint(std::uint64_t(v));
    return *this;
  }
  Pb& str(int field, const std::string& s) {
    key(field, 2);
    varint(s.size());
    b += s;
    return *this;
  }
  Pb& msg(int field, const Pb& m) { return str(field, m.b); }
};

Pb tensor_type(const std::vector<std::string>& dims) {
  Pb shape;
  for (const auto& d : dims) {
    Pb dim;
    if (!d.empty() && std::isdigit(static_cast<unsigned char>(d[0]))) dim.i64(1, std::stoll(d));
    else dim.str(2, d);
    shape.msg(1, dim);
  }
  Pb tensor;
  tensor.i64(1, 1).msg(2, shape);  // elem_type FLOAT
  Pb type;
  type.msg(1, tensor);
  return type;
}

Pb value_info(const std::string& name, const std::vector<std::string>& dims) {
  Pb v;
  v.str(1, name).msg(2, tensor_type(dims));
  return v;
}

Pb ints_attr(const std::string& name, const std::vector<std::int64_t>& v) {
  Pb a;
  a.str(1, name);
  for (auto x : v) a.i64(8, x);
  a.i64(20, 7);  // AttributeType INTS
  return a;
}

// image [1,1,H,W] -> Conv(Sobel x, Sobel y) -> features [1,2,H/s,W/s]
std::string write_gradient_model(const std::filesystem::path& file, int stride) {
  const float k[18] = {-1, 0, 1, -2, 0, 2, -1, 0, 1, -1, -2, -1, 0, 0, 0, 1, 2, 1};
  Pb w;
  for (std::int64_t d : {2, 1, 3, 3}) w.i64(1, d);
  w.i64(2, 1).str(8, "W").str(9, std::string(reinterpret_cast<const char*>(k), sizeof k));
  Pb node;
  node.str(1, "image").str(1, "W").str(2, "features").str(3, "conv").str(4, "Conv");
  node.msg(5, ints_attr("kernel_shape", {3, 3}));
  node.msg(5, ints_attr("pads", {1, 1, 1, 1}));
  node.msg(5, ints_attr("strides", {stride, stride}));
  Pb graph;
  graph.msg(1, node).str(2, "gradient_descriptor").msg(5, w);
  graph.msg(11, value_info("image", {"1", "1", "H", "W"}));
  graph.msg(12, value_info("features", {"1", "2", "h", "w"}));
  Pb opset;
  opset.str(1, "").i64(2, 11);
  Pb model;
  model.i64(1, 7).str(2, "orthonav-test").msg(7, graph).msg(8, opset);
  std::ofstream(file, std::ios::binary) << model.b;
  return file.string();
}

const maps::GeoRaster& naip2016() {
  static const maps::GeoRaster r = maps::GeoRaster::open(
      std::string(ORTHONAV_SHARED_DIR) + "/data/naip_nd_2009_2020_4dates/m_4709963_se_14_1_20160816.tif");
  return r;
}

}  // namespace

TEST(LearnedMatcher, MissingOrBrokenModelIsABackendErrorNotACrash) {
  LearnedMatcherOptions missing;
  missing.model_path = "/nonexistent/model.onnx";
  OnnxDenseMatcher none(missing);
  EXPECT_FALSE(none.loaded());
  EXPECT_NE(none.load_error().find("not found"), std::string::npos);
  MatchRequest r;
  r.image = cv::Mat(720, 960, CV_8UC3, cv::Scalar::all(100));
  const SatelliteFix f = none.match(r, naip2016());
  EXPECT_FALSE(f.ok);
  EXPECT_EQ(f.reason, NoFixReason::kBackendError);

  const auto junk = std::filesystem::temp_directory_path() / ("orthonav_junk_" + std::to_string(::getpid()) + ".onnx");
  std::ofstream(junk) << "this is not a model";
  LearnedMatcherOptions bad;
  bad.model_path = junk.string();
  OnnxDenseMatcher broken(bad);
  EXPECT_FALSE(broken.loaded());
  EXPECT_FALSE(broken.load_error().empty());
  std::filesystem::remove(junk);
}

TEST(LearnedMatcher, ContractModelsMatchThroughTheSharedPipeline) {
  const auto dir = std::filesystem::temp_directory_path() / ("orthonav_onnx_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  const auto cam = vtest::test_camera();
  for (int stride : {1, 2}) {
    LearnedMatcherOptions o;
    o.model_path = write_gradient_model(dir / ("grad_s" + std::to_string(stride) + ".onnx"), stride);
    OnnxDenseMatcher m(o);
    ASSERT_TRUE(m.loaded()) << m.load_error();
    std::mt19937 rng(21);
    int hits = 0, false_fixes = 0;
    for (int i = 0; i < 4; ++i) {
      const vtest::Trial t = vtest::make_trial(naip2016(), cam, rng, vtest::TrialOptions{}, 5.0 + i);
      const SatelliteFix f = m.match(t.request, naip2016());
      EXPECT_EQ(f.t_frame_s, 5.0 + i);
      EXPECT_EQ(f.diag.backend, "onnx-dense");
      if (!f.ok) continue;
      (geo::horizontal_error_m(f.position, t.truth) <= 20.0 ? hits : false_fixes)++;
    }
    EXPECT_EQ(false_fixes, 0) << "stride " << stride;
    EXPECT_GE(hits, 3) << "stride " << stride;  // same epoch: a plain gradient network suffices
  }
  std::printf("[vision] TensorRT component in this build: %s\n", tensorrt_available() ? "yes" : "no");
  std::filesystem::remove_all(dir);
}
