#include "coordinator/curve.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cctype>
#include <cerrno>
#include <cstring>
#include <set>
#include <sstream>
#include <zmq.hpp>

#include "proto/message_io.h"

namespace matscan::jobs {
namespace {

std::string Trimmed(const std::string& s) {
  const size_t begin = s.find_first_not_of(" \t\r\n");
  if (begin == std::string::npos) return "";
  const size_t end = s.find_last_not_of(" \t\r\n");
  return s.substr(begin, end - begin + 1);
}

// Creates `path` (never an existing one) holding `text` + "\n", fsynced.
void CreateExclusive(const std::string& path, const std::string& text, mode_t mode) {
  const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, mode);
  if (fd < 0) {
    throw KeyError(path + (errno == EEXIST
                               ? ": exists; not overwritten"
                               : ": cannot create (" + std::string(std::strerror(errno)) + ")"));
  }
  const std::string line = text + "\n";
  const bool ok = ::write(fd, line.data(), line.size()) == static_cast<ssize_t>(line.size()) &&
                  ::fchmod(fd, mode) == 0 && ::fsync(fd) == 0;
  const std::string reason = std::strerror(errno);
  ::close(fd);
  if (!ok) {
    ::unlink(path.c_str());
    throw KeyError(path + ": write failed (" + reason + ")");
  }
}

}  // namespace

bool IsZ85Key(const std::string& text) {
  if (text.size() != kZ85KeyChars) return false;
  uint8_t bytes[32];
  return zmq_z85_decode(bytes, text.c_str()) != nullptr;
}

KeyPair GenerateKeyPair() {
  char pub[kZ85KeyChars + 1], secret[kZ85KeyChars + 1];
  if (zmq_curve_keypair(pub, secret) != 0)
    throw KeyError(std::string("zmq_curve_keypair failed: ") + zmq_strerror(zmq_errno()));
  return {pub, secret};
}

std::string PublicKeyOf(const std::string& secret_key) {
  char pub[kZ85KeyChars + 1];
  if (!IsZ85Key(secret_key) || zmq_curve_public(pub, secret_key.c_str()) != 0)
    throw KeyError("not a CURVE secret key (40 Z85 characters)");
  return pub;
}

std::string ReadKeyFile(const std::string& path) {
  std::string text;
  try {
    text = Trimmed(ReadFileToString(path));
  } catch (const MessageIoError& e) {
    throw KeyError(e.what());
  }
  if (!IsZ85Key(text)) throw KeyError(path + ": not a CURVE key (one line of 40 Z85 characters)");
  return text;
}

void WriteKeyPair(const std::string& base, const KeyPair& keys) {
  const std::string secret = base + ".key", pub = base + ".pub";
  struct stat st;
  if (::stat(pub.c_str(), &st) == 0) throw KeyError(pub + ": exists; not overwritten");
  CreateExclusive(secret, keys.secret_key, 0600);
  try {
    CreateExclusive(pub, keys.public_key, 0644);
  } catch (const KeyError&) {
    ::unlink(secret.c_str());
    throw;
  }
}

CurveKeys LoadClientKeys(const std::string& server_public_file,
                         const std::string& secret_key_file) {
  if (server_public_file.empty() && secret_key_file.empty()) return {};
  if (server_public_file.empty())
    throw KeyError("a client key needs the coordinator's public key too (--server-key)");
  if (secret_key_file.empty())
    throw KeyError("the coordinator's public key needs a client key too (--key)");
  CurveKeys keys;
  keys.server_public = ReadKeyFile(server_public_file);
  keys.secret_key = ReadKeyFile(secret_key_file);
  try {
    keys.public_key = PublicKeyOf(keys.secret_key);
  } catch (const KeyError& e) {
    throw KeyError(secret_key_file + ": " + e.what());
  }
  return keys;
}

void ApplyClient(zmq::socket_t& socket, const CurveKeys& keys) {
  if (!keys.enabled()) return;
  socket.set(zmq::sockopt::curve_serverkey, keys.server_public);
  socket.set(zmq::sockopt::curve_publickey, keys.public_key);
  socket.set(zmq::sockopt::curve_secretkey, keys.secret_key);
}

void ApplyServer(zmq::socket_t& socket, const std::string& secret_key) {
  socket.set(zmq::sockopt::curve_server, 1);
  socket.set(zmq::sockopt::curve_secretkey, secret_key);
  socket.set(zmq::sockopt::zap_domain, std::string(kZapDomain));
}

std::string KeysDir(const std::string& data_dir) { return data_dir + "/keys"; }
std::string CoordinatorKeyBase(const std::string& data_dir) {
  return KeysDir(data_dir) + "/coordinator";
}
std::string AllowListPath(const std::string& data_dir) { return KeysDir(data_dir) + "/allowed"; }

std::string CheckClientName(const std::string& name) {
  if (name.empty() || name.size() > 64) return "must be 1..64 characters";
  for (const char c : name) {
    if (!(std::isalnum(static_cast<unsigned char>(c)) || std::strchr("._:@-", c)))
      return "may hold only letters, digits and . _ : @ -";
  }
  return "";
}

std::vector<AllowedKey> ParseAllowList(const std::string& text, const std::string& path) {
  std::vector<AllowedKey> out;
  std::set<std::string> keys, names;
  std::istringstream in(text);
  std::string line;
  for (int number = 1; std::getline(in, line); ++number) {
    std::istringstream words(line);
    std::string key, name, extra;
    words >> key >> name >> extra;
    if (key.empty() || key[0] == '#') continue;
    const std::string where = path + ":" + std::to_string(number) + ": ";
    if (!IsZ85Key(key))
      throw KeyError(where + "not a CURVE public key (40 Z85 characters): '" + key + "'");
    if (name.empty()) throw KeyError(where + "the key has no name (want `<key> <name>`)");
    if (!extra.empty()) throw KeyError(where + "more than `<key> <name>`");
    if (const std::string e = CheckClientName(name); !e.empty())
      throw KeyError(where + "name '" + name + "' " + e);
    if (!keys.insert(key).second) throw KeyError(where + "key " + key + " appears twice");
    if (!names.insert(name).second) throw KeyError(where + "name '" + name + "' appears twice");
    out.push_back({key, name, number});
  }
  return out;
}

std::vector<AllowedKey> ReadAllowList(const std::string& path) {
  struct stat st;
  if (::stat(path.c_str(), &st) != 0 && errno == ENOENT) return {};
  try {
    return ParseAllowList(ReadFileToString(path), path);
  } catch (const MessageIoError& e) {
    throw KeyError(e.what());
  }
}

}  // namespace matscan::jobs
