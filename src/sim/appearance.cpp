#include "sim/appearance.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <numbers>
#include <vector>

#include <opencv2/imgproc.hpp>

#include "sim/random.hpp"
#include "sim/sim_error.hpp"

namespace orthonav::sim {

namespace {

constexpr double kPi = std::numbers::pi;

inline float smoothstep(float e0, float e1, float x) {
  const float t = std::clamp((x - e0) / (e1 - e0), 0.0f, 1.0f);
  return t * t * (3.0f - 2.0f * t);
}

// Multi-octave value noise on a coarse "field" grid (one field pixel = `factor` image pixels),
// roughly zero-mean with unit standard deviation. Smooth interpolation (smoothstep weights).
cv::Mat value_noise(Rng& rng, cv::Size field_size, double field_px_m, double cell_m, int octaves) {
  cv::Mat out = cv::Mat::zeros(field_size, CV_32FC1);
  double weight_sq = 0.0;
  for (int o = 0; o < octaves; ++o) {
    const double cell_px = std::max(1.0, cell_m / std::pow(2.0, o) / field_px_m);
    const double w = std::pow(0.55, o);
    weight_sq += w * w;
    const int gw = static_cast<int>(field_size.width / cell_px) + 3;
    const int gh = static_cast<int>(field_size.height / cell_px) + 3;
    std::vector<float> grid(static_cast<size_t>(gw) * gh);
    for (float& g : grid) g = static_cast<float>(rng.normal());
    // Random sub-cell offset per octave so lattices of different octaves do not line up.
    const double ox = rng.uniform(0.0, 1.0), oy = rng.uniform(0.0, 1.0);
    for (int y = 0; y < field_size.height; ++y) {
      const double gy = y / cell_px + oy;
      const int i0 = static_cast<int>(gy);
      const float fy = smoothstep(0.0f, 1.0f, static_cast<float>(gy - i0));
      float* row = out.ptr<float>(y);
      for (int x = 0; x < field_size.width; ++x) {
        const double gx = x / cell_px + ox;
        const int j0 = static_cast<int>(gx);
        const float fx = smoothstep(0.0f, 1.0f, static_cast<float>(gx - j0));
        const float* g0 = &grid[static_cast<size_t>(i0) * gw + j0];
        const float* g1 = g0 + gw;
        const float a = g0[0] + fx * (g0[1] - g0[0]);
        const float b = g1[0] + fx * (g1[1] - g1[0]);
        row[x] += static_cast<float>(w) * (a + fy * (b - a));
      }
    }
  }
  // Bilinear value noise has a standard deviation ~0.6 of its lattice values.
  out *= 1.0 / (0.6 * std::sqrt(weight_sq));
  return out;
}

// Rows [y0, y1) of a field upsampled to image resolution (exactly as a global resize would).
// Evaluates coarse fields at image resolution, one image row at a time: bilinear, aligned like
// a global cv::resize by `factor`, without materialising full-resolution planes.
class FieldSampler {
 public:
  FieldSampler(std::vector<const cv::Mat*> fields, int factor, int width)
      : fields_(std::move(fields)), factor_(factor), j0_(width), fx_(width),
        rows_(fields_.size() * static_cast<size_t>(fields_[0]->cols)) {
    const int fw = fields_[0]->cols;
    for (int x = 0; x < width; ++x) {
      const double g = (x + 0.5) / factor - 0.5;
      const int j = static_cast<int>(std::floor(g));
      j0_[x] = std::clamp(j, 0, std::max(0, fw - 2));
      fx_[x] = fw < 2 || j < 0 ? 0.0f : (j > fw - 2 ? 1.0f : static_cast<float>(g - j));
    }
  }
  // Prepares image row y; then value(k, x) is field k at pixel (x, y).
  void set_row(int y) {
    const int fh = fields_[0]->rows, fw = fields_[0]->cols;
    const double g = (y + 0.5) / factor_ - 0.5;
    int i = static_cast<int>(std::floor(g));
    float f = static_cast<float>(g - i);
    if (i < 0) i = 0, f = 0.0f;
    if (i > fh - 2) i = std::max(0, fh - 2), f = fh > 1 ? 1.0f : 0.0f;
    const int i1 = std::min(i + 1, fh - 1);
    for (size_t k = 0; k < fields_.size(); ++k) {
      const float* r0 = fields_[k]->ptr<float>(i);
      const float* r1 = fields_[k]->ptr<float>(i1);
      float* dst = &rows_[k * fw];
      for (int j = 0; j < fw; ++j) dst[j] = r0[j] + f * (r1[j] - r0[j]);
    }
  }
  float value(size_t k, int x) const {
    const float* r = &rows_[k * fields_[0]->cols + j0_[x]];
    return fields_[0]->cols < 2 ? r[0] : r[0] + fx_[x] * (r[1] - r[0]);
  }

 private:
  std::vector<const cv::Mat*> fields_;
  int factor_;
  std::vector<int> j0_;
  std::vector<float> fx_;
  std::vector<float> rows_;
};

// Stateless per-pixel noise, so the texture does not depend on how the image is cut into strips.
inline float hash_noise(uint64_t seed, int x, int y) {
  const uint64_t h = mix64(seed ^ (static_cast<uint64_t>(static_cast<uint32_t>(y)) << 32 | static_cast<uint32_t>(x)));
  // Sum of two uniforms: triangular, zero mean, sd ~0.41; cheap and smooth enough after blurring.
  const float a = static_cast<float>(h & 0xFFFFFF) * (1.0f / 16777216.0f);
  const float b = static_cast<float>((h >> 24) & 0xFFFFFF) * (1.0f / 16777216.0f);
  return a + b - 1.0f;
}

struct Colour {
  float b, g, r;
};

// Ground-cover colours of another season (BGR, 0..1, lit surface), one theme per flight; the
// appearance look-up walks through a theme cyclically.
using Palette = std::array<Colour, 5>;
constexpr std::array<Palette, 3> kSeasonThemes{{
    // late summer, dry: straw, olive, pale green, brown, dark green
    {{{0.36f, 0.60f, 0.70f}, {0.20f, 0.42f, 0.44f}, {0.30f, 0.55f, 0.45f}, {0.20f, 0.32f, 0.45f}, {0.12f, 0.28f, 0.18f}}},
    // autumn: orange-brown, ochre, dark green, olive, ploughed soil
    {{{0.17f, 0.33f, 0.52f}, {0.22f, 0.45f, 0.60f}, {0.10f, 0.24f, 0.16f}, {0.20f, 0.40f, 0.42f}, {0.22f, 0.30f, 0.38f}}},
    // spring: lush green, yellow-green, soil, dark green, pale
    {{{0.16f, 0.46f, 0.28f}, {0.20f, 0.58f, 0.48f}, {0.22f, 0.30f, 0.38f}, {0.12f, 0.30f, 0.18f}, {0.35f, 0.55f, 0.45f}}},
}};
// Brightness levels of built and bare surfaces in another year (resurfaced roads, new roofs,
// wet or dry gravel): only the grey level changes, the hue is kept.
constexpr std::array<float, 5> kBuiltLevels{0.30f, 0.55f, 0.42f, 0.68f, 0.24f};

template <size_t N>
Colour palette_at(const std::array<Colour, N>& pal, const std::array<int, N>& order, float t) {
  const float fl = std::floor(t);
  const int k = static_cast<int>(fl);
  const float f = smoothstep(0.0f, 1.0f, t - fl);
  const int n = static_cast<int>(N);
  const Colour& a = pal[order[((k % n) + n) % n]];
  const Colour& c = pal[order[(((k + 1) % n) + n) % n]];
  return {a.b + f * (c.b - a.b), a.g + f * (c.g - a.g), a.r + f * (c.r - a.r)};
}

template <size_t N>
float level_at(const std::array<float, N>& levels, const std::array<int, N>& order, float t) {
  const float fl = std::floor(t);
  const int k = static_cast<int>(fl);
  const float f = smoothstep(0.0f, 1.0f, t - fl);
  const int n = static_cast<int>(N);
  return levels[order[((k % n) + n) % n]] + f * (levels[order[(((k + 1) % n) + n) % n]] - levels[order[((k % n) + n) % n]]);
}

inline float luma_of(const Colour& c) { return 0.114f * c.b + 0.587f * c.g + 0.299f * c.r; }

// A rotated rectangle of changed content (raster pixels).
struct Patch {
  std::array<cv::Point2f, 4> corners;
  cv::Rect bbox;
  int kind;  // 0 parcel recolour/retexture, 1 new building, 2 removed structure
  Colour colour;
  float luma_contrast;         // parcel: gain of the original local detail (may be negative)
  float stripe_period_px, stripe_angle, stripe_amp;
  cv::Point2f shadow_offset_px;  // building: where its cast shadow falls
};

Patch make_patch(Rng& rng, int kind, double cx, double cy, double len_px, double wid_px, double angle) {
  Patch p;
  p.kind = kind;
  const double c = std::cos(angle), s = std::sin(angle);
  const double hx = 0.5 * len_px, hy = 0.5 * wid_px;
  const std::array<std::pair<double, double>, 4> k{{{-hx, -hy}, {hx, -hy}, {hx, hy}, {-hx, hy}}};
  float minx = 1e30f, miny = 1e30f, maxx = -1e30f, maxy = -1e30f;
  for (int i = 0; i < 4; ++i) {
    p.corners[i] = cv::Point2f(static_cast<float>(cx + c * k[i].first - s * k[i].second),
                               static_cast<float>(cy + s * k[i].first + c * k[i].second));
    minx = std::min(minx, p.corners[i].x);
    maxx = std::max(maxx, p.corners[i].x);
    miny = std::min(miny, p.corners[i].y);
    maxy = std::max(maxy, p.corners[i].y);
  }
  p.bbox = cv::Rect(cv::Point(static_cast<int>(std::floor(minx)) - 2, static_cast<int>(std::floor(miny)) - 2),
                    cv::Point(static_cast<int>(std::ceil(maxx)) + 3, static_cast<int>(std::ceil(maxy)) + 3));
  p.colour = kSeasonThemes[0][static_cast<size_t>(rng.uniform_int(0, 4))];
  p.luma_contrast = static_cast<float>(rng.uniform(-0.6, 0.9));
  p.stripe_period_px = 0.0f;
  p.stripe_angle = static_cast<float>(rng.uniform(0.0, kPi));
  p.stripe_amp = 0.0f;
  p.shadow_offset_px = {0.0f, 0.0f};
  return p;
}

}  // namespace

cv::Mat apply_season(const cv::Mat& bgr, const cv::Mat& valid_in, const SeasonParams& params) {
  if (bgr.empty() || bgr.type() != CV_8UC3) throw SimError("season change needs a CV_8UC3 BGR image");
  if (!valid_in.empty() && (valid_in.size() != bgr.size() || valid_in.type() != CV_8UC1)) {
    throw SimError("season change: the valid mask must be CV_8UC1 of the image size");
  }
  if (!(params.gsd_m > 0.0)) throw SimError("season change: ground resolution must be positive");
  const float s = static_cast<float>(std::clamp(params.strength, 0.0, 1.5));
  if (s <= 0.0f) return bgr.clone();

  const int W = bgr.cols, H = bgr.rows;
  const double gsd = params.gsd_m;
  auto px = [&](double metres) { return std::max(0.5, metres / gsd); };
  Rng rng(derive_seed(params.seed, "season"));

  // --- Spatial fields (different places change differently), ~4 m per field pixel. ---
  const int factor = std::clamp(static_cast<int>(std::lround(4.0 / gsd)), 1, 16);
  const cv::Size fsize((W + factor - 1) / factor, (H + factor - 1) / factor);
  const double fpx_m = factor * gsd;
  const cv::Mat f_region_veg = value_noise(rng, fsize, fpx_m, 350.0, 2);  // look-up phase, vegetation
  const cv::Mat f_region_built = value_noise(rng, fsize, fpx_m, 350.0, 2);  // look-up phase, built/bare
  const cv::Mat f_amount = value_noise(rng, fsize, fpx_m, 150.0, 2);     // how far vegetation changes
  cv::Mat f_bright = value_noise(rng, fsize, fpx_m, 160.0, 3);           // local exposure / albedo (as a gain)
  cv::exp(f_bright * (0.15 * s), f_bright);
  const cv::Mat f_hue_a = value_noise(rng, fsize, fpx_m, 300.0, 2);      // colour balance B
  const cv::Mat f_hue_b = value_noise(rng, fsize, fpx_m, 300.0, 2);      // colour balance R
  const cv::Mat f_tex = value_noise(rng, fsize, fpx_m, 70.0, 3);         // fine texture: kept / faded / inverted
  const cv::Mat f_cov = value_noise(rng, fsize, fpx_m, 40.0, 2);         // new grain strength
  const cv::Mat f_band = value_noise(rng, fsize, fpx_m, 90.0, 3);        // 1-3 m structure: kept / faded / inverted

  // The appearance look-up: palette order and phase drawn per seed.
  const Palette& theme = kSeasonThemes[static_cast<size_t>(rng.uniform_int(0, static_cast<int>(kSeasonThemes.size()) - 1))];
  std::array<int, 5> veg_order{};
  std::array<int, kBuiltLevels.size()> built_order{};
  for (size_t i = 0; i < veg_order.size(); ++i) veg_order[i] = static_cast<int>(i);
  for (size_t i = 0; i < built_order.size(); ++i) built_order[i] = static_cast<int>(i);
  for (size_t i = veg_order.size() - 1; i > 0; --i) std::swap(veg_order[i], veg_order[rng.uniform_int(0, static_cast<int>(i))]);
  for (size_t i = built_order.size() - 1; i > 0; --i) std::swap(built_order[i], built_order[rng.uniform_int(0, static_cast<int>(i))]);
  const float veg_phase = static_cast<float>(rng.uniform(0.0, 5.0));
  const float built_phase = static_cast<float>(rng.uniform(0.0, 5.0));

  // --- Global changes: another sensor, another day. ---
  const float gamma = static_cast<float>(std::exp(s * rng.uniform(-0.25, 0.25)));
  const float contrast = static_cast<float>(1.0 + s * rng.uniform(-0.20, 0.15));
  const Colour tint{static_cast<float>(1.0 + s * rng.uniform(-0.08, 0.08)), 1.0f,
                    static_cast<float>(1.0 + s * rng.uniform(-0.08, 0.08))};
  // Sun moved: existing shadows are lifted, shadows are cast afresh in another direction.
  const double shadow_shift_m = rng.uniform(6.0, 11.0);
  const double shadow_dir = rng.uniform(0.0, 2.0 * kPi);
  const cv::Point2f shadow_shift(static_cast<float>(px(shadow_shift_m) * std::cos(shadow_dir)),
                                 static_cast<float>(px(shadow_shift_m) * std::sin(shadow_dir)));
  const uint64_t tex_seed = derive_seed(params.seed, "season-texture");
  // Re-shading of micro-relief by the moved sun: a bas-relief difference along the change of sun
  // direction, over about a metre.
  const double relight_dir = rng.uniform(0.0, 2.0 * kPi);
  const int relight_dx = static_cast<int>(std::lround(px(1.0) * std::cos(relight_dir)));
  const int relight_dy = static_cast<int>(std::lround(px(1.0) * std::sin(relight_dir)));
  const float relight_gain = static_cast<float>(rng.uniform(1.4, 1.8));

  // --- Local content changes: field parcels, new buildings, removed structures. ---
  std::vector<Patch> patches;
  const double area_km2 = W * gsd * H * gsd / 1e6;
  const auto count = [&](double per_km2) { return static_cast<int>(std::lround(per_km2 * area_km2 * s)); };
  for (int i = 0, n = count(15.0); i < n; ++i) {
    Patch p = make_patch(rng, 0, rng.uniform(0, W), rng.uniform(0, H), px(rng.uniform(30, 140)),
                         px(rng.uniform(20, 80)), rng.uniform(0, kPi));
    p.colour = theme[static_cast<size_t>(rng.uniform_int(0, static_cast<int>(theme.size()) - 1))];
    if (rng.uniform() < 0.6) {  // ploughed / mown stripes
      p.stripe_period_px = static_cast<float>(px(rng.uniform(1.5, 5.0)));
      p.stripe_amp = static_cast<float>(rng.uniform(0.03, 0.08));
    }
    patches.push_back(p);
  }
  for (int i = 0, n = count(6.0); i < n; ++i) {
    Patch p = make_patch(rng, 1, rng.uniform(0, W), rng.uniform(0, H), px(rng.uniform(8, 22)), px(rng.uniform(7, 15)),
                         rng.uniform(0, kPi));
    const std::array<Colour, 4> roofs{{{0.25f, 0.30f, 0.55f}, {0.45f, 0.45f, 0.46f}, {0.18f, 0.19f, 0.22f}, {0.62f, 0.64f, 0.66f}}};
    p.colour = roofs[static_cast<size_t>(rng.uniform_int(0, 3))];
    p.shadow_offset_px = shadow_shift * 1.4f;
    patches.push_back(p);
  }
  for (int i = 0, n = count(6.0); i < n; ++i) {
    patches.push_back(make_patch(rng, 2, rng.uniform(0, W), rng.uniform(0, H), px(rng.uniform(10, 25)),
                                 px(rng.uniform(8, 18)), rng.uniform(0, kPi)));
  }

  const double sigma_local = px(6.0);    // neighbourhood for "locally dark" (shadow) and local mean
  const double sigma_detail = px(0.9);   // fine texture band: what point features live on
  const double sigma_mid = px(3.0);      // upper end of the crown / roof / car scale
  const int down = std::max(1, static_cast<int>(sigma_local / 4.0));
  const int grain = std::max(1, static_cast<int>(std::lround(px(1.5))));
  // Strips and halos on multiples of the reduced grids, so every strip samples the same global lattice.
  const int unit = down * grain;
  const int strip_rows = std::max(1, 512 / unit) * unit;
  int halo = static_cast<int>(std::ceil(3.0 * sigma_local + std::hypot(shadow_shift.x, shadow_shift.y) * 1.5)) + 4;
  halo = (halo + unit - 1) / unit * unit;
  // Tone curve as a table (pow per pixel is the single most expensive operation otherwise).
  constexpr int kLut = 4096;
  constexpr float kLutMax = 2.0f;
  std::vector<float> tone(kLut + 1);
  for (int i = 0; i <= kLut; ++i) {
    const float v = kLutMax * static_cast<float>(i) / kLut;
    tone[i] = 0.5f + contrast * (std::pow(v, gamma) - 0.5f);
  }
  cv::Mat out(H, W, CV_8UC3);
  // Strip buffers live across strips: reallocating ~100 MB per strip costs more than the arithmetic.
  cv::Mat img, luma, local_mean, mid_mean, fine_base, energy, small, small_blur, shadow, shadow_new, tex, lattice, lattice_up;
  cv::Mat patch_id, building_shadow;
  enum Field : size_t { kRegionVeg, kRegionBuilt, kAmount, kBright, kHueA, kHueB, kTex, kCov, kBand };
  FieldSampler fields({&f_region_veg, &f_region_built, &f_amount, &f_bright, &f_hue_a, &f_hue_b, &f_tex, &f_cov, &f_band},
                      factor, W);

  for (int y0 = 0; y0 < H; y0 += strip_rows) {
    const int y1 = std::min(H, y0 + strip_rows);
    const int ya = std::max(0, y0 - halo), yb = std::min(H, y1 + halo);
    const int sh = yb - ya;  // rows of the haloed strip
    bgr.rowRange(ya, yb).convertTo(img, CV_32FC3, 1.0 / 255.0);
    luma.create(sh, W, CV_32FC1);
    for (int y = 0; y < sh; ++y) {
      const cv::Vec3f* p = img.ptr<cv::Vec3f>(y);
      float* l = luma.ptr<float>(y);
      for (int x = 0; x < W; ++x) l[x] = 0.114f * p[x][0] + 0.587f * p[x][1] + 0.299f * p[x][2];
    }
    cv::GaussianBlur(luma, fine_base, cv::Size(0, 0), sigma_detail, 0, cv::BORDER_REFLECT);
    // Wide neighbourhood mean and texture energy at reduced resolution (both are smooth).
    {
      const cv::Size small_size((W + down - 1) / down, (sh + down - 1) / down);
      cv::resize(luma, small, small_size, 0, 0, cv::INTER_AREA);
      cv::GaussianBlur(small, small_blur, cv::Size(0, 0), sigma_local / down, 0, cv::BORDER_REFLECT);
      cv::resize(small_blur, local_mean, luma.size(), 0, 0, cv::INTER_LINEAR);
      cv::GaussianBlur(small, small_blur, cv::Size(0, 0), sigma_mid / down, 0, cv::BORDER_REFLECT);
      cv::resize(small_blur, mid_mean, luma.size(), 0, 0, cv::INTER_LINEAR);
      cv::Mat detail_sq = luma - fine_base;
      detail_sq = detail_sq.mul(detail_sq);
      cv::resize(detail_sq, small, small_size, 0, 0, cv::INTER_AREA);
      cv::GaussianBlur(small, small_blur, cv::Size(0, 0), 0.6 * sigma_local / down, 0, cv::BORDER_REFLECT);
      cv::sqrt(small_blur, small_blur);
      cv::resize(small_blur, energy, luma.size(), 0, 0, cv::INTER_LINEAR);
    }
    // Shadows: dark in absolute terms and relative to the neighbourhood.
    shadow.create(sh, W, CV_32FC1);
    for (int y = 0; y < sh; ++y) {
      const float* l = fine_base.ptr<float>(y);
      const float* m = local_mean.ptr<float>(y);
      float* o = shadow.ptr<float>(y);
      for (int x = 0; x < W; ++x) {
        o[x] = smoothstep(0.80f, 0.50f, l[x] / (m[x] + 1e-3f)) * smoothstep(0.40f, 0.18f, l[x]);
      }
    }
    cv::GaussianBlur(shadow, shadow, cv::Size(0, 0), px(0.4), 0, cv::BORDER_REFLECT);
    const cv::Matx23f shift(1, 0, shadow_shift.x, 0, 1, shadow_shift.y);
    cv::warpAffine(shadow, shadow_new, shift, shadow.size(), cv::INTER_LINEAR, cv::BORDER_REFLECT);
    // New grain: band-limited stateless noise (fine), and a coarser grain from a coarse lattice.
    tex.create(sh, W, CV_32FC1);
    for (int y = 0; y < sh; ++y) {
      float* t = tex.ptr<float>(y);
      for (int x = 0; x < W; ++x) t[x] = hash_noise(tex_seed, x, ya + y);
    }
    cv::GaussianBlur(tex, tex, cv::Size(0, 0), px(0.6), 0, cv::BORDER_REFLECT);
    cv::Mat tex_coarse;
    {
      const int ga = ya / grain, gb = (yb + grain - 1) / grain + 1;
      lattice.create(gb - ga, (W + grain - 1) / grain + 1, CV_32FC1);
      for (int y = 0; y < lattice.rows; ++y) {
        float* t = lattice.ptr<float>(y);
        for (int x = 0; x < lattice.cols; ++x) t[x] = 2.0f * hash_noise(tex_seed ^ 0x5bd1e995ull, x, ga + y);
      }
      cv::resize(lattice, lattice_up, cv::Size(lattice.cols * grain, lattice.rows * grain), 0, 0, cv::INTER_CUBIC);
      tex_coarse = lattice_up(cv::Rect(0, ya - ga * grain, W, sh));
    }
    const int r0 = y0 - ya, r1 = y1 - ya;  // rows [y0, y1) within the haloed strip

    // Content patches overlapping this strip, rasterised into a label plane.
    patch_id.create(y1 - y0, W, CV_16SC1);
    patch_id.setTo(cv::Scalar(-1));
    building_shadow.create(y1 - y0, W, CV_8UC1);
    building_shadow.setTo(cv::Scalar(0));
    for (size_t i = 0; i < patches.size(); ++i) {
      const Patch& p = patches[i];
      const cv::Rect sb = p.bbox + cv::Point(cvRound(p.shadow_offset_px.x), cvRound(p.shadow_offset_px.y));
      if ((p.bbox | sb).y > y1 || (p.bbox | sb).br().y < y0) continue;
      std::array<cv::Point, 4> pts;
      if (p.kind == 1) {
        for (int k = 0; k < 4; ++k) {
          pts[k] = cv::Point(cvRound((p.corners[k].x + p.shadow_offset_px.x) * 16),
                             cvRound((p.corners[k].y + p.shadow_offset_px.y - static_cast<float>(y0)) * 16));
        }
        cv::fillConvexPoly(building_shadow, pts.data(), 4, cv::Scalar(255), cv::LINE_AA, 4);
      }
      for (int k = 0; k < 4; ++k) pts[k] = cv::Point(cvRound(p.corners[k].x * 16), cvRound((p.corners[k].y - static_cast<float>(y0)) * 16));
      cv::fillConvexPoly(patch_id, pts.data(), 4, cv::Scalar(static_cast<double>(i)), cv::LINE_8, 4);
    }

    for (int y = r0; y < r1; ++y) {
      const int yo = y - r0;  // row in the output strip
      const int gy = y0 + yo;
      const cv::Vec3f* src = img.ptr<cv::Vec3f>(y);
      const float* l = luma.ptr<float>(y);
      const float* lm = local_mean.ptr<float>(y);
      const float* lmid = mid_mean.ptr<float>(y);
      const float* lf = fine_base.ptr<float>(y);
      const float* lf_fwd = fine_base.ptr<float>(std::clamp(y + relight_dy, 0, sh - 1));
      const float* lf_back = fine_base.ptr<float>(std::clamp(y - relight_dy, 0, sh - 1));
      const float* en = energy.ptr<float>(y);
      const float* sd = shadow.ptr<float>(y);
      const float* sn = shadow_new.ptr<float>(y);
      const float* tx = tex.ptr<float>(y);
      const float* txc = tex_coarse.ptr<float>(y);
      fields.set_row(gy);
      const int16_t* pid = patch_id.ptr<int16_t>(yo);
      const uint8_t* bsh = building_shadow.ptr<uint8_t>(yo);
      const uint8_t* val = valid_in.empty() ? nullptr : valid_in.ptr<uint8_t>(gy);
      cv::Vec3b* dst = out.ptr<cv::Vec3b>(gy);
      const cv::Vec3b* orig = bgr.ptr<cv::Vec3b>(gy);
      for (int x = 0; x < W; ++x) {
        if (val && !val[x]) {
          dst[x] = orig[x];
          continue;
        }
        const float b = src[x][0], g = src[x][1], r = src[x][2];
        const float inv_sum = 1.0f / (b + g + r + 1e-3f);
        const float exg = (2.0f * g - r - b) * inv_sum;
        const float veg = smoothstep(0.03f, 0.14f, exg);
        const float open = smoothstep(0.05f, 0.025f, en[x]);  // smooth meadow / field, not forest or town
        const float inv_y = 1.0f / (l[x] + 1e-3f);

        // 1. Sun moved: lift old shadows, cast new ones (on base and detail alike).
        const float shade = (1.0f + s * 1.2f * sd[x]) * (1.0f - s * 0.65f * sn[x] * (1.0f - 0.6f * sd[x]));
        const float relit = s * relight_gain *
                            (lf_fwd[std::clamp(x + relight_dx, 0, W - 1)] - lf_back[std::clamp(x - relight_dx, 0, W - 1)]);
        // Structure of 1-3 m (crowns, roof facets, cars) kept, faded or inverted by region: the scale
        // where another year's sun, growth and clutter differ most, and point features live.
        const float band_gain = std::clamp(0.1f + 0.9f * fields.value(kBand, x), -0.8f, 1.0f);
        const float base = (lmid[x] + (1.0f + s * (band_gain - 1.0f)) * (lf[x] - lmid[x])) * shade;
        const float detail = (l[x] - lf[x]) * shade;

        // 2. Appearance look-up: the local brightness (and, on vegetation, colour) walks through
        //    another season's levels, so uniform regions change uniformly, boundaries between
        //    different regions persist, and the brightness order of neighbours is scrambled
        //    (sometimes reversed) - which is what defeats intensity-based descriptors.
        float cb = b * inv_y, cg = g * inv_y, cr = r * inv_y;
        const float t_veg = 9.0f * base + 6.0f * exg + 1.5f * fields.value(kRegionVeg, x) + veg_phase;
        const float t_built = 9.0f * base + 5.0f * (b - r) * inv_sum + 1.5f * fields.value(kRegionBuilt, x) + built_phase;
        const Colour c_veg = palette_at(theme, veg_order, t_veg);
        const float w_veg = s * veg * std::clamp(0.75f + 0.4f * fields.value(kAmount, x), 0.3f, 1.0f);
        const float w_built = s * (1.0f - veg) * 0.8f;
        // Keep a little of the old brightness structure so illumination within a region survives.
        const float relief = 0.5f + 0.5f * std::clamp(base / (lm[x] + 1e-3f), 0.5f, 1.5f);
        const float y_veg = luma_of(c_veg) * relief;
        const float y_built = level_at(kBuiltLevels, built_order, t_built) * relief;
        float yv = base + w_veg * (y_veg - base) + w_built * (y_built - base);
        {
          const float inv_t = 1.0f / (luma_of(c_veg) + 1e-3f);
          cb += w_veg * (c_veg.b * inv_t - cb);
          cg += w_veg * (c_veg.g * inv_t - cg);
          cr += w_veg * (c_veg.r * inv_t - cr);
          // Built surfaces weather toward grey.
          const float grey = 0.25f * w_built;
          cb += grey * (1.0f - cb);
          cg += grey * (1.0f - cg);
          cr += grey * (1.0f - cr);
        }

        // 3. Fine texture: kept, faded or inverted, varying over the ground; new grain on top.
        const float natural = 0.85f + 0.15f * veg;
        const float tex_gain = std::clamp(0.2f + 0.8f * fields.value(kTex, x), -0.6f, 1.1f);
        const float keep = 1.0f + s * natural * (tex_gain - 1.0f);
        const float new_tex = s * natural * std::max(0.0f, 0.6f + 0.6f * fields.value(kCov, x)) * (0.05f * tx[x] + 0.06f * txc[x]);
        yv += keep * detail + new_tex * (0.5f + lm[x]) + relit;

        // 4. Local albedo / exposure and colour balance fields.
        yv *= fields.value(kBright, x);
        cb *= 1.0f + s * 0.10f * fields.value(kHueA, x);
        cr *= 1.0f + s * 0.10f * fields.value(kHueB, x);

        // 5. Content patches: parcels on open land only, new and removed small buildings.
        const int id = pid[x];
        if (id >= 0) {
          const Patch& p = patches[static_cast<size_t>(id)];
          if (p.kind == 0) {
            const float w = open * veg;
            const float ty = luma_of(p.colour);
            float y_new = ty + p.luma_contrast * (yv - lm[x]) + 0.5f * new_tex;
            if (p.stripe_period_px > 0.0f) {
              const float ph = (std::cos(p.stripe_angle) * static_cast<float>(x) + std::sin(p.stripe_angle) * static_cast<float>(gy)) /
                               p.stripe_period_px;
              y_new += p.stripe_amp * std::sin(2.0f * static_cast<float>(kPi) * ph) * (1.0f + 0.5f * tx[x]);
            }
            yv += w * (y_new - yv);
            cb += w * (p.colour.b / ty - cb);
            cg += w * (p.colour.g / ty - cg);
            cr += w * (p.colour.r / ty - cr);
          } else if (p.kind == 1) {
            const float ty = luma_of(p.colour);
            yv = ty * (1.0f + 0.15f * txc[x]);
            cb = p.colour.b / ty;
            cg = p.colour.g / ty;
            cr = p.colour.r / ty;
          } else {
            // Removed: the neighbourhood's mean with grass-like texture.
            yv = lm[x] * (1.0f + 0.2f * tx[x]);
            cb = 0.75f, cg = 1.15f, cr = 0.95f;
          }
        } else if (bsh[x]) {
          yv *= 1.0f - 0.45f * (static_cast<float>(bsh[x]) / 255.0f);
        }

        // 6. Global tone and tint.
        {
          const float t = std::clamp(yv, 0.0f, kLutMax) * (kLut / kLutMax);
          const int i = std::min(static_cast<int>(t), kLut - 1);
          yv = tone[i] + (t - static_cast<float>(i)) * (tone[i + 1] - tone[i]);
        }
        dst[x] = cv::Vec3b(cv::saturate_cast<uint8_t>(yv * cb * tint.b * 255.0f), cv::saturate_cast<uint8_t>(yv * cg * 255.0f),
                           cv::saturate_cast<uint8_t>(yv * cr * tint.r * 255.0f));
      }
    }
  }
  return out;
}

}  // namespace orthonav::sim
