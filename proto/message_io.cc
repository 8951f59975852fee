#include "proto/message_io.h"

#include <google/protobuf/io/tokenizer.h>
#include <google/protobuf/message.h>
#include <google/protobuf/text_format.h>
#include <google/protobuf/unknown_field_set.h>
#include <google/protobuf/util/json_util.h>
#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <sstream>

namespace matscan {
namespace {

namespace pb = google::protobuf;

bool EndsWith(const std::string& s, const std::string& suffix) {
  return s.size() >= suffix.size() && s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

// Name of the first field (dotted path) whose tag the message type does not know.
bool FindUnknownField(const pb::Message& message, const std::string& prefix, std::string* where) {
  const pb::Reflection* reflection = message.GetReflection();
  if (!reflection->GetUnknownFields(message).empty()) {
    const pb::UnknownFieldSet& unknown = reflection->GetUnknownFields(message);
    *where = prefix + "#" + std::to_string(unknown.field(0).number());
    return true;
  }
  std::vector<const pb::FieldDescriptor*> fields;
  reflection->ListFields(message, &fields);
  for (const pb::FieldDescriptor* field : fields) {
    if (field->cpp_type() != pb::FieldDescriptor::CPPTYPE_MESSAGE) continue;
    const std::string name = prefix.empty() ? field->name() : prefix + "." + field->name();
    if (field->is_repeated()) {
      const int n = reflection->FieldSize(message, field);
      for (int i = 0; i < n; ++i) {
        if (FindUnknownField(reflection->GetRepeatedMessage(message, field, i),
                             name + "[" + std::to_string(i) + "]", where)) {
          return true;
        }
      }
    } else if (FindUnknownField(reflection->GetMessage(message, field), name, where)) {
      return true;
    }
  }
  return false;
}

class TextErrorCollector : public pb::io::ErrorCollector {
 public:
  void AddError(int line, pb::io::ColumnNumber column, const std::string& message) override {
    if (first_.empty()) {
      first_ = "line " + std::to_string(line + 1) + " column " + std::to_string(column + 1) + ": " +
               message;
    }
  }
  void AddWarning(int, pb::io::ColumnNumber, const std::string&) override {}
  const std::string& first() const { return first_; }

 private:
  std::string first_;
};

}  // namespace

MessageFormat FormatForPath(const std::string& path) {
  if (EndsWith(path, ".pb")) return MessageFormat::kBinary;
  if (EndsWith(path, ".json")) return MessageFormat::kJson;
  if (EndsWith(path, ".txtpb") || EndsWith(path, ".textproto") || EndsWith(path, ".pbtxt")) {
    return MessageFormat::kText;
  }
  throw MessageIoError(path + ": unknown file type (expected .pb, .json, .txtpb, .textproto or .pbtxt)");
}

std::string ReadFileToString(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw MessageIoError(path + ": cannot open (" + std::strerror(errno) + ")");
  std::ostringstream buffer;
  buffer << in.rdbuf();
  if (in.bad()) throw MessageIoError(path + ": read failed");
  return buffer.str();
}

void WriteStringToFileAtomic(const std::string& path, const std::string& data) {
  const std::string tmp = path + ".tmp." + std::to_string(::getpid());
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) throw MessageIoError(path + ": cannot create (" + std::strerror(errno) + ")");
  size_t done = 0;
  while (done < data.size()) {
    const ssize_t n = ::write(fd, data.data() + done, data.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) {
      const std::string reason = std::strerror(errno);
      ::close(fd);
      ::unlink(tmp.c_str());
      throw MessageIoError(path + ": write failed (" + reason + ")");
    }
    done += static_cast<size_t>(n);
  }
  // Durable before it is visible: the data, then the name, then the directory.
  if (::fsync(fd) != 0 || ::close(fd) != 0) {
    const std::string reason = std::strerror(errno);
    ::unlink(tmp.c_str());
    throw MessageIoError(path + ": write failed (" + reason + ")");
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0) {
    const std::string reason = std::strerror(errno);
    ::unlink(tmp.c_str());
    throw MessageIoError(path + ": cannot rename into place (" + reason + ")");
  }
  const size_t slash = path.find_last_of('/');
  const std::string dir = slash == std::string::npos ? "." : (slash == 0 ? "/" : path.substr(0, slash));
  const int dfd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (dfd >= 0) {
    ::fsync(dfd);
    ::close(dfd);
  }
}

std::string ToJson(const pb::Message& message, bool pretty) {
  pb::util::JsonPrintOptions options;
  options.preserve_proto_field_names = true;
  options.always_print_primitive_fields = true;
  options.add_whitespace = pretty;
  std::string out;
  const auto status = pb::util::MessageToJsonString(message, &out, options);
  if (!status.ok()) throw MessageIoError("cannot print JSON: " + std::string(status.message()));
  return out;
}

void FromJson(const std::string& json, pb::Message* message, const std::string& what) {
  message->Clear();
  pb::util::JsonParseOptions options;
  options.ignore_unknown_fields = false;
  const auto status = pb::util::JsonStringToMessage(json, message, options);
  if (!status.ok()) {
    throw MessageIoError(what + ": not a valid " + message->GetTypeName() + " JSON (" +
                         std::string(status.message()) + ")");
  }
}

void FromText(const std::string& text, pb::Message* message, const std::string& what) {
  message->Clear();
  TextErrorCollector errors;
  pb::TextFormat::Parser parser;
  parser.RecordErrorsTo(&errors);
  if (!parser.ParseFromString(text, message)) {
    throw MessageIoError(what + ": not a valid " + message->GetTypeName() + " text proto (" +
                         errors.first() + ")");
  }
}

std::string ToText(const pb::Message& message) {
  std::string out;
  pb::TextFormat::PrintToString(message, &out);
  return out;
}

void ReadMessage(const std::string& path, pb::Message* message) {
  const MessageFormat format = FormatForPath(path);
  const std::string data = ReadFileToString(path);
  if (data.empty()) throw MessageIoError(path + ": file is empty");
  switch (format) {
    case MessageFormat::kBinary: {
      message->Clear();
      if (!message->ParseFromString(data)) {
        throw MessageIoError(path + ": not a valid " + message->GetTypeName() +
                             " (truncated or corrupt binary protobuf)");
      }
      std::string where;
      if (FindUnknownField(*message, "", &where)) {
        throw MessageIoError(path + ": not a " + message->GetTypeName() +
                             " (unknown field " + where + "; a file of another message type?)");
      }
      break;
    }
    case MessageFormat::kJson:
      FromJson(data, message, path);
      break;
    case MessageFormat::kText:
      FromText(data, message, path);
      break;
  }
}

void WriteMessage(const std::string& path, const pb::Message& message) {
  std::string data;
  switch (FormatForPath(path)) {
    case MessageFormat::kBinary:
      if (!message.SerializeToString(&data)) throw MessageIoError(path + ": cannot serialise");
      break;
    case MessageFormat::kJson:
      data = ToJson(message) + "\n";
      break;
    case MessageFormat::kText:
      data = ToText(message);
      break;
  }
  WriteStringToFileAtomic(path, data);
}

}  // namespace matscan
