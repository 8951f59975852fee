// Writes the fuzz targets' seed corpora (tests/fuzz/corpus/<target>/) from
// the project's own messages, scenes, plans, rendered camera frames and the
// controller contract's replies. Deterministic: running it again rewrites
// the same files. Usage (from the fuzz build, ops/build makes it):
//   build/fuzz/tests/fuzz/fuzz_make_seeds tests/fuzz/corpus

#include <sys/socket.h>
#include <unistd.h>

#include <google/protobuf/descriptor.h>
#include <google/protobuf/reflection.h>
#include <opencv2/imgcodecs.hpp>

#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>

#include "coordinator/wire.h"
#include "proto/message_io.h"
#include "rig_agent/capture_plan.h"
#include "rig_agent/rig_client.h"
#include "rig_agent/sim/image_io.h"
#include "rig_agent/sim/render.h"
#include "rig_agent/sim/scene.h"
#include "storage/checksum.h"
#include "tests/fuzz/frames.h"

using namespace matscan;
namespace fs = std::filesystem;
namespace pb = google::protobuf;

namespace {

const std::string kScenes = MATSCAN_SOURCE_DIR "/rig_agent/sim/scenes";
std::string out_root;

void Write(const std::string& target, const std::string& name, const std::string& bytes) {
  fs::create_directories(out_root + "/" + target);
  std::ofstream(out_root + "/" + target + "/" + name, std::ios::binary) << bytes;
}

std::string Body(const Envelope& e) { return e.SerializeAsString(); }

// Every scalar of `m` (and of its singular sub-messages, two levels down)
// set to something plausible: a message of each kind the protocol has.
void Fill(pb::Message* m, int depth) {
  const pb::Descriptor* d = m->GetDescriptor();
  const pb::Reflection* r = m->GetReflection();
  for (int i = 0; i < d->field_count(); ++i) {
    const pb::FieldDescriptor* f = d->field(i);
    if (f->real_containing_oneof() && i > 0 && f->containing_oneof()->field(0) != f) continue;
    if (f->is_repeated()) {
      if (f->cpp_type() == pb::FieldDescriptor::CPPTYPE_MESSAGE && depth < 2) {
        Fill(r->AddMessage(m, f), depth + 1);
      } else if (f->cpp_type() == pb::FieldDescriptor::CPPTYPE_STRING) {
        r->AddString(m, f, "v00_light0.png");
      } else if (f->cpp_type() == pb::FieldDescriptor::CPPTYPE_UINT64) {
        r->AddUInt64(m, f, 3);
      }
      continue;
    }
    switch (f->cpp_type()) {
      case pb::FieldDescriptor::CPPTYPE_INT32: r->SetInt32(m, f, 2); break;
      case pb::FieldDescriptor::CPPTYPE_INT64: r->SetInt64(m, f, 1700000000000000); break;
      case pb::FieldDescriptor::CPPTYPE_UINT32: r->SetUInt32(m, f, 4096); break;
      case pb::FieldDescriptor::CPPTYPE_UINT64: r->SetUInt64(m, f, 7); break;
      case pb::FieldDescriptor::CPPTYPE_DOUBLE: r->SetDouble(m, f, 0.5); break;
      case pb::FieldDescriptor::CPPTYPE_FLOAT: r->SetFloat(m, f, 0.25f); break;
      case pb::FieldDescriptor::CPPTYPE_BOOL: r->SetBool(m, f, true); break;
      case pb::FieldDescriptor::CPPTYPE_ENUM:
        r->SetEnum(m, f, f->enum_type()->value(f->enum_type()->value_count() - 1));
        break;
      case pb::FieldDescriptor::CPPTYPE_STRING:
        r->SetString(m, f, f->name().find("sha256") != std::string::npos ? Sha256Hex("matscan") : "shoe-0001");
        break;
      case pb::FieldDescriptor::CPPTYPE_MESSAGE:
        if (depth < 2) Fill(r->MutableMessage(m, f), depth + 1);
        break;
    }
  }
}

std::vector<std::string> Chunks(const std::string& blob, size_t chunk, uint64_t first_request,
                                size_t from = 0) {
  std::vector<std::string> bodies;
  const std::string sha = Sha256Hex(blob);
  for (size_t off = from; off < blob.size(); off += chunk) {
    Envelope e;
    UploadChunk* c = e.mutable_upload_chunk();
    c->set_request_id(first_request++);
    c->set_sha256(sha);
    c->set_size(blob.size());
    c->set_offset(off);
    c->set_data(blob.substr(off, chunk));
    bodies.push_back(Body(e));
  }
  return bodies;
}

std::string Query(const std::string& blob, uint64_t request_id) {
  Envelope e;
  e.mutable_blob_query()->set_request_id(request_id);
  e.mutable_blob_query()->set_sha256(Sha256Hex(blob));
  e.mutable_blob_query()->set_size(blob.size());
  return Body(e);
}

// --- PNG: tiny frames of a rendered swatch --------------------------------

std::vector<std::pair<std::string, std::string>> Pngs() {
  std::vector<std::pair<std::string, std::string>> out;
  for (unsigned depth : {8u, 16u}) {
    Scene scene;
    ReadMessage(kScenes + "/swatch_leather.txtpb", &scene);
    scene.mutable_sensor()->set_bit_depth(depth);
    scene.set_width(32);
    scene.set_height(24);
    const Scene resolved = ResolveScene(scene, kScenes, "swatch_leather.txtpb");
    RenderOptions options;
    options.threads = 1;
    Renderer renderer(resolved, options);
    RigView light;
    light.light_levels = {1.0};
    out.emplace_back("swatch_light0_" + std::to_string(depth) + "bit.png",
                     EncodePng(renderer.Render(light), 1));
    RigView pattern;
    pattern.projector = {{5, 1.0}};
    out.emplace_back("swatch_pattern5_" + std::to_string(depth) + "bit.png",
                     EncodePng(renderer.Render(pattern), 9));
  }
  // Grey and RGBA files (DecodePng expands or drops), 8 and 16 bits.
  cv::Mat grey(12, 16, CV_8U), rgba(12, 16, CV_16UC4);
  for (int y = 0; y < 12; ++y) {
    for (int x = 0; x < 16; ++x) {
      grey.at<uint8_t>(y, x) = static_cast<uint8_t>(16 * x + y);
      rgba.at<cv::Vec4w>(y, x) = cv::Vec4w(4000 * x, 5000 * y, 60000, 65535);
    }
  }
  for (auto& [name, mat] : {std::pair{std::string("grey_8bit.png"), grey}, {"rgba_16bit.png", rgba}}) {
    std::vector<uint8_t> bytes;
    cv::imencode(".png", mat, bytes);
    out.emplace_back(name, std::string(bytes.begin(), bytes.end()));
  }
  return out;
}

// --- Modbus: the controller's replies to fuzz_modbus.cc's requests -----------

std::string Word(uint16_t v) { return {static_cast<char>(v >> 8), static_cast<char>(v & 0xff)}; }

// Each request's well-formed reply PDU (function code onwards), in order.
std::vector<std::string> ReplyPdus() {
  auto echo = [](uint8_t fc, uint16_t a, uint16_t b) { return std::string(1, fc) + Word(a) + Word(b); };
  std::string status = std::string("\x04\x0e", 2);
  // READY|HOMED|IN_POSITION|LIGHTS_SETTLED|PROJECTOR_SETTLED, position -12345
  // (a negative int32, high word first), no fault, seq 6, 6 lights, protocol 1.
  const int32_t position = -12345;
  for (uint16_t v : {uint16_t{0x6b}, static_cast<uint16_t>(static_cast<uint32_t>(position) >> 16),
                     static_cast<uint16_t>(static_cast<uint32_t>(position) & 0xffff), uint16_t{0},
                     uint16_t{6}, uint16_t{6}, uint16_t{1}}) {
    status += Word(v);
  }
  return {
      status,
      std::string("\x03\x04", 2) + Word(300) + Word(60),  // SPEED, ACCEL
      std::string("\x02\x01\x00", 3),                       // EMERGENCY_STOP clear
      std::string("\x04\x02", 2) + Word(750),               // LIGHT_ACTUAL[3]
      echo(0x10, 1, 2),                                     // TARGET
      echo(0x06, 5, 7),                                     // MOVE_SEQ
      echo(0x06, 0, 1),                                     // COMMAND move
      echo(0x06, 18, 500),                                  // LIGHT_LEVEL[2]
      echo(0x0f, 0, 8),                                     // LIGHT_ON coils
      echo(0x05, 8, 0xff00),                                // PROJECTOR_ON
      echo(0x06, 32, 9),                                    // PROJECTOR_PATTERN
      echo(0x06, 6, 1500),                                  // WATCHDOG_MS
      echo(0x0f, 0, 9),                                     // SafeOff: coils
      echo(0x06, 32, 0),                                    // SafeOff: pattern
  };
}

// A connection's byte stream: MBAP headers (transaction ids from 1, as a
// fresh libmodbus context numbers them, unit 1) around the PDUs.
std::string Stream(const std::vector<std::string>& pdus) {
  std::string s;
  uint16_t tid = 1;
  for (const std::string& pdu : pdus) {
    s += Word(tid++) + Word(0) + Word(static_cast<uint16_t>(pdu.size() + 1)) + std::string(1, '\x01') + pdu;
  }
  return s;
}

std::string Exception(const std::string& pdu, uint8_t code) {
  return {static_cast<char>(static_cast<uint8_t>(pdu[0]) | 0x80), static_cast<char>(code)};
}

// The all-well stream must read back as written through a real RigClient:
// else the seeds are not what the contract's controller says.
void CheckModbusSeed(const std::string& stream) {
  int sv[2];
  if (::socketpair(AF_UNIX, SOCK_STREAM, 0, sv) != 0) throw std::runtime_error("socketpair");
  if (::write(sv[1], stream.data(), stream.size()) != static_cast<ssize_t>(stream.size()))
    throw std::runtime_error("write");
  ::shutdown(sv[1], SHUT_WR);
  rig::RigClientOptions o;
  o.reconnect_attempts = 0;
  bool given = false;
  o.connect_socket = [&] { return given ? -1 : (given = true, sv[0]); };
  rig::RigClient c(o);
  c.Connect();
  const rig::RigStatus s = c.ReadStatus();
  uint16_t speed = 0, accel = 0;
  c.ReadMotion(&speed, &accel);
  if (s.position != -12345 || !s.ValidForCapture() || s.light_count != 6 || speed != 300 ||
      accel != 60 || c.EmergencyStop() || c.LightActual(3) != 750) {
    throw std::runtime_error("modbus seed: the replies do not read back as written");
  }
  ::close(sv[1]);
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 2) {
    std::cerr << "usage: fuzz_make_seeds CORPUS_DIR   (e.g. tests/fuzz/corpus)\n";
    return 2;
  }
  out_root = argv[1];
  try {
    const auto pngs = Pngs();
    for (const auto& [name, bytes] : pngs) Write("png", name, bytes);
    const std::string frame = pngs[0].second;

    // Capture plans: the agent's tests' plans and the completed forms.
    RigCalibration calibration;
    ReadMessage(kScenes + "/rig.txtpb", &calibration);
    const std::vector<std::pair<std::string, std::string>> plans = {
        {"default.txtpb", "# every default\n"},
        {"two_angles.txtpb", "skip_structured_light: true\nangles_deg: [0, 135]\n"
                             "lights { light: 0 level: 1000 } lights { light: 3 level: 400 }\nexposure_ms: 12\n"},
        {"light_spin.txtpb", "mode: LIGHT_SPIN\nframes_per_revolution: 4\nlights { light: 1 level: 800 }\n"},
        {"structured_light.txtpb", "angles_deg: [0, 90, 180, 270]\ngray_code_images: 40\n"},
    };
    for (const auto& [name, text] : plans) {
      Write("plan", name, text);
      CapturePlan p;
      FromText(text, &p, name);
      Write("plan", "complete_" + name, ToText(rig::CompletePlan(p, calibration)));
    }

    // Scenes: the repository's own.
    for (const auto& entry : fs::directory_iterator(kScenes)) {
      const std::string name = entry.path().filename().string();
      if (name.rfind("rig", 0) == 0) continue;  // calibrations, not scenes
      Write("scene", name, ReadFileToString(entry.path().string()));
    }

    // Wire: one envelope of every body kind, on a DEALER and on the ROUTER
    // (a routing frame first); a real chunk and a real submission.
    const pb::OneofDescriptor* body = Envelope::descriptor()->FindOneofByName("body");
    std::vector<std::pair<std::string, Envelope>> envelopes;
    for (int i = 0; i < body->field_count(); ++i) {
      Envelope e;
      Fill(e.GetReflection()->MutableMessage(&e, body->field(i)), 0);
      envelopes.emplace_back(body->field(i)->name(), e);
    }
    {
      Envelope e;
      e.ParseFromString(Chunks(frame, 1 << 20, 41)[0]);
      envelopes.emplace_back("upload_chunk_frame", e);
      Envelope s;
      Submit* submit = s.mutable_submit();
      submit->set_request_id(42);
      submit->set_batch("nightly");
      submit->set_object("swatch-0001");
      CaptureManifest manifest;
      manifest.set_object("swatch-0001");
      CapturePlan p;
      FromText(plans[1].second, &p, "plan");
      *manifest.mutable_plan() = rig::CompletePlan(p, calibration);
      *manifest.mutable_calibration() = calibration;
      manifest.set_state(CaptureManifest::COMPLETE);
      CapturedFrame* f = manifest.add_frames();
      f->set_file("v00_light0.png");
      f->set_kind(CapturedFrame::LIGHT);
      submit->set_manifest(ToText(manifest));
      CaptureFile* file = submit->add_files();
      file->set_name("v00_light0.png");
      file->set_sha256(Sha256Hex(frame));
      file->set_size(frame.size());
      envelopes.emplace_back("submit_capture", s);
    }
    for (const auto& [name, e] : envelopes) {
      Write("wire", "dealer_" + name, fuzz::JoinFrames({jobs::kProtocol, Body(e)}));
      Write("wire", "router_" + name,
            fuzz::JoinFrames({std::string("\0\x80\x00\x41\xa7", 5), jobs::kProtocol, Body(e)}));
    }

    // Upload: whole uploads in chunks, a resumed one, a query first, a
    // checksum that does not match, the empty blob.
    const std::string small = pngs[2].second.substr(0, 3000);
    Write("upload", "frame_in_1k_chunks", fuzz::JoinFrames(Chunks(frame, 1024, 1)));
    {
      std::vector<std::string> b = {Query(small, 1)};
      for (const std::string& c : Chunks(small, 700, 2)) b.push_back(c);
      Write("upload", "query_then_chunks", fuzz::JoinFrames(b));
      std::vector<std::string> resumed = Chunks(small, 1000, 10);
      resumed.resize(2);
      resumed.push_back(Query(small, 12));
      for (const std::string& c : Chunks(small, 1000, 13, 2000)) resumed.push_back(c);
      resumed.push_back(Query(small, 14));
      Write("upload", "resumed", fuzz::JoinFrames(resumed));
    }
    {
      std::vector<std::string> bad = Chunks(small, 1500, 1);
      Envelope e;
      e.ParseFromString(bad.back());
      e.mutable_upload_chunk()->mutable_data()->back() ^= 1;  // one bit flipped in transit
      bad.back() = Body(e);
      Write("upload", "bad_checksum", fuzz::JoinFrames(bad));
      Write("upload", "empty_blob", fuzz::JoinFrames({Query("", 1)}));
    }

    // Modbus: well-formed replies, a busy answer retried, a refused target,
    // a connection lost mid-way and the rest on the next one.
    const std::vector<std::string> pdus = ReplyPdus();
    const std::string ok = Stream(pdus);
    CheckModbusSeed(ok);
    Write("modbus", "all_well", fuzz::JoinFrames({ok}));
    {
      std::vector<std::string> busy = pdus;
      busy.insert(busy.begin() + 6, Exception(pdus[6], 0x06));  // COMMAND: server device busy
      Write("modbus", "command_busy", fuzz::JoinFrames({Stream(busy)}));
      std::vector<std::string> refused = pdus;
      refused[4] = Exception(pdus[4], 0x03);  // TARGET: illegal data value
      Write("modbus", "target_refused", fuzz::JoinFrames({Stream(refused)}));
      const std::vector<std::string> before(pdus.begin(), pdus.begin() + 3);
      const std::vector<std::string> after(pdus.begin() + 3, pdus.end());
      Write("modbus", "reconnect", fuzz::JoinFrames({Stream(before), Stream(after)}));
    }
  } catch (const std::exception& e) {
    std::cerr << "fuzz_make_seeds: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
