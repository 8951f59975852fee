#pragma once
// Reading and writing protobuf messages as files, by extension:
//   .pb                      binary wire format
//   .json                    canonical JSON (proto field names kept, snake_case)
//   .txtpb .textproto .pbtxt text format
// Every failure throws MessageIoError whose what() is one line naming the file
// and the problem.

#include <stdexcept>
#include <string>

namespace google::protobuf {
class Message;
}

namespace matscan {

class MessageIoError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

enum class MessageFormat { kBinary, kJson, kText };

// The format chosen by the path's extension; throws for any other extension.
MessageFormat FormatForPath(const std::string& path);

// Parses the whole file into `message` (cleared first). Rejects an empty file,
// a truncated or malformed one, and one holding fields `message`'s type does not
// have (the usual sign of a file of another message type).
void ReadMessage(const std::string& path, google::protobuf::Message* message);

// Writes atomically and durably (WriteStringToFileAtomic): a crash never
// leaves a half-written file under the final name.
void WriteMessage(const std::string& path, const google::protobuf::Message& message);

// Canonical JSON with proto field names and every field printed.
std::string ToJson(const google::protobuf::Message& message, bool pretty = true);
// Parses canonical JSON; throws MessageIoError naming `what` on failure.
void FromJson(const std::string& json, google::protobuf::Message* message,
              const std::string& what);

// Parses/prints protobuf text format; throws MessageIoError naming `what`.
void FromText(const std::string& text, google::protobuf::Message* message,
              const std::string& what);
std::string ToText(const google::protobuf::Message& message);

// Reads a whole file into a string; throws MessageIoError naming the file.
std::string ReadFileToString(const std::string& path);
// Writes a whole file atomically and durably: a temporary file beside it,
// fsync, rename, fsync of the directory. Throws MessageIoError.
void WriteStringToFileAtomic(const std::string& path, const std::string& data);

}  // namespace matscan
