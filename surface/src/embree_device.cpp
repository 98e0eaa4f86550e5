#include "embree_device.h"

#include <cstring>
#include <mutex>

#include "carpus/surface/error.h"

namespace carpus::detail {
namespace {

thread_local std::string lastError;

void errorCallback(void*, RTCError code, const char* message) {
  lastError = std::string("Embree error ") + std::to_string(static_cast<int>(code)) + ": " + (message ? message : "");
}

}  // namespace

RTCDevice embreeDevice() {
  static RTCDevice device = [] {
    RTCDevice d = rtcNewDevice(nullptr);
    if (!d) throw InternalError("Embree: cannot create a device (error " + std::to_string(static_cast<int>(rtcGetDeviceError(nullptr))) + ")");
    rtcSetDeviceErrorFunction(d, errorCallback, nullptr);
    return d;
  }();
  return device;
}

void checkEmbree(const char* what) {
  const RTCError e = rtcGetDeviceError(embreeDevice());
  if (e != RTC_ERROR_NONE) {
    const std::string msg = lastError.empty() ? std::string("Embree error ") + std::to_string(static_cast<int>(e)) : lastError;
    lastError.clear();
    throw InternalError(std::string(what) + ": " + msg);
  }
}

namespace {
// A new scene with high build quality.
RTCScene newScene() {
  RTCScene scene = rtcNewScene(embreeDevice());
  checkEmbree("rtcNewScene");
  rtcSetSceneBuildQuality(scene, RTC_BUILD_QUALITY_HIGH);
  return scene;
}

// Commits geometry g, attaches it to the scene (which then owns it) and commits the scene.
void commitWith(RTCScene scene, RTCGeometry g) {
  rtcCommitGeometry(g);
  rtcAttachGeometry(scene, g);
  rtcReleaseGeometry(g);
  rtcCommitScene(scene);
  checkEmbree("rtcCommitScene");
}
}  // namespace

EmbreeScene EmbreeScene::triangles(const std::vector<float>& vertices, const std::vector<unsigned>& indices) {
  if (vertices.empty() || indices.empty()) CARPUS_THROW_INPUT("Embree scene: no triangles");
  RTCDevice dev = embreeDevice();
  EmbreeScene s;
  s.scene_ = newScene();
  rtcSetSceneFlags(s.scene_, RTC_SCENE_FLAG_ROBUST);
  RTCGeometry g = rtcNewGeometry(dev, RTC_GEOMETRY_TYPE_TRIANGLE);
  checkEmbree("rtcNewGeometry");
  const std::size_t nv = vertices.size() / 3, nt = indices.size() / 3;
  auto* vb = static_cast<float*>(rtcSetNewGeometryBuffer(g, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3,
                                                         3 * sizeof(float), nv));
  auto* ib = static_cast<unsigned*>(rtcSetNewGeometryBuffer(g, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3,
                                                            3 * sizeof(unsigned), nt));
  if (!vb || !ib) {
    rtcReleaseGeometry(g);
    checkEmbree("rtcSetNewGeometryBuffer");
    throw InternalError("Embree: cannot allocate geometry buffers");
  }
  std::memcpy(vb, vertices.data(), vertices.size() * sizeof(float));
  std::memcpy(ib, indices.data(), indices.size() * sizeof(unsigned));
  commitWith(s.scene_, g);
  return s;
}

namespace {
void boxBounds(const RTCBoundsFunctionArguments* args) {
  const float* b = static_cast<const float*>(args->geometryUserPtr) + 6 * static_cast<std::size_t>(args->primID);
  RTCBounds* o = args->bounds_o;
  o->lower_x = b[0];
  o->lower_y = b[1];
  o->lower_z = b[2];
  o->upper_x = b[3];
  o->upper_y = b[4];
  o->upper_z = b[5];
}
}  // namespace

EmbreeScene EmbreeScene::boxes(std::vector<float> bounds) {
  if (bounds.empty() || bounds.size() % 6 != 0) CARPUS_THROW_INPUT("Embree scene: no boxes");
  RTCDevice dev = embreeDevice();
  EmbreeScene s;
  s.boxes_ = std::make_shared<std::vector<float>>(std::move(bounds));
  s.scene_ = newScene();
  RTCGeometry g = rtcNewGeometry(dev, RTC_GEOMETRY_TYPE_USER);
  checkEmbree("rtcNewGeometry");
  rtcSetGeometryUserPrimitiveCount(g, static_cast<unsigned>(s.boxes_->size() / 6));
  rtcSetGeometryUserData(g, s.boxes_->data());
  rtcSetGeometryBoundsFunction(g, boxBounds, nullptr);
  commitWith(s.scene_, g);
  return s;
}

}  // namespace carpus::detail
