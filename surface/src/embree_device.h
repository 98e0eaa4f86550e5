// Move-only RAII wrappers of Embree 3 objects (internal; Embree never appears in public headers).
// One process-wide device; its error callback records the last error, and every wrapper call
// checks it and throws carpus::InternalError (or InvalidInput for bad geometry).
#pragma once

#include <embree3/rtcore.h>

#include <memory>
#include <string>
#include <vector>

namespace carpus::detail {

/// The shared Embree device (created on first use, thread-safe).
RTCDevice embreeDevice();
/// Throws if the device reports an error; `what` names the operation.
void checkEmbree(const char* what);

class EmbreeScene {
 public:
  EmbreeScene() = default;
  ~EmbreeScene() { reset(); }
  EmbreeScene(EmbreeScene&& o) noexcept : scene_(o.scene_), boxes_(std::move(o.boxes_)) { o.scene_ = nullptr; }
  EmbreeScene& operator=(EmbreeScene&& o) noexcept {
    if (this != &o) {
      reset();
      scene_ = o.scene_;
      boxes_ = std::move(o.boxes_);
      o.scene_ = nullptr;
    }
    return *this;
  }
  EmbreeScene(const EmbreeScene&) = delete;
  EmbreeScene& operator=(const EmbreeScene&) = delete;

  /// A committed scene of one triangle geometry (vertices xyz interleaved, triangles 3 indices each).
  static EmbreeScene triangles(const std::vector<float>& vertices, const std::vector<unsigned>& indices);
  /// A committed scene of axis-aligned boxes (6 floats each: lower xyz, upper xyz) as one user
  /// geometry, for point queries only (no ray casts): primitive i is box i.
  static EmbreeScene boxes(std::vector<float> bounds);
  RTCScene scene() const { return scene_; }
  /// Point query at x (already in the scene's centred frame, rounded to float here) with the given
  /// float radius; `callback` gets `state` as its user pointer.
  void pointQuery(const double* x, float radius, RTCPointQueryFunction callback, void* state) const {
    alignas(16) RTCPointQuery q;
    q.x = static_cast<float>(x[0]);
    q.y = static_cast<float>(x[1]);
    q.z = static_cast<float>(x[2]);
    q.time = 0;
    q.radius = radius;
    RTCPointQueryContext ctx;
    rtcInitPointQueryContext(&ctx);
    rtcPointQuery(scene_, &q, &ctx, callback, state);
  }
  void reset() {
    if (scene_) rtcReleaseScene(scene_);
    scene_ = nullptr;
    boxes_.reset();
  }

 private:
  RTCScene scene_ = nullptr;
  std::shared_ptr<std::vector<float>> boxes_;  // the user geometry's boxes (boxes())
};

}  // namespace carpus::detail
