#pragma once
// CURVE security of the job system (proto/PROTOCOL.md §11): key files, the
// coordinator's allow-list of client keys, and setting sockets up as a CURVE
// client or server. Keys are ZeroMQ Z85 text (40 characters, zmq_curve_keypair).
//
// Files: NAME.key holds a secret key (mode 0600), NAME.pub its public key,
// one line each. The coordinator's keys are DATA/keys/coordinator.key/.pub and
// its allow-list DATA/keys/allowed: one `<public key> <name>` per line; blank
// lines and lines starting with '#' are skipped ('#' is a Z85 character, but
// never the first of a group: no key starts with it).

#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

namespace zmq {
class socket_t;
}  // namespace zmq

namespace matscan::jobs {

// A key file or allow-list that cannot be read or does not hold what it
// should; the message names the file (and line, or field).
class KeyError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

inline constexpr size_t kZ85KeyChars = 40;
// The ZAP domain of the coordinator's ROUTER (RFC 27).
inline constexpr char kZapDomain[] = "matscan";

// A client's keys. Empty = plaintext (a loopback coordinator without keys).
struct CurveKeys {
  std::string server_public;  // the coordinator's public key
  std::string public_key;     // ours
  std::string secret_key;
  bool enabled() const { return !secret_key.empty(); }
};

struct KeyPair {
  std::string public_key, secret_key;
};

// True when `text` is 40 Z85 characters that decode to a 32-byte key.
bool IsZ85Key(const std::string& text);
KeyPair GenerateKeyPair();
// The public key of a Z85 secret key. Throws KeyError.
std::string PublicKeyOf(const std::string& secret_key);

// The one key in a key file (trailing whitespace ignored). Throws KeyError
// naming the file: missing, unreadable, or not one Z85 key.
std::string ReadKeyFile(const std::string& path);
// Writes BASE.key (mode 0600) and BASE.pub. Never overwrites: throws
// KeyError when either exists (and leaves nothing behind on a failure).
void WriteKeyPair(const std::string& base, const KeyPair& keys);

// A client's keys from key files: the coordinator's public key file and our
// secret key file; our public key is derived from it. Both empty = plaintext;
// one without the other is a KeyError, as is a bad file.
CurveKeys LoadClientKeys(const std::string& server_public_file, const std::string& secret_key_file);

// Sets a socket up as a CURVE client of `keys.server_public` (before it
// connects). Nothing when keys are not enabled.
void ApplyClient(zmq::socket_t& socket, const CurveKeys& keys);
// Sets a socket up as a CURVE server with `secret_key` whose peers are
// authenticated by the ZAP handler of domain kZapDomain (before it binds).
void ApplyServer(zmq::socket_t& socket, const std::string& secret_key);

// The coordinator's files under its data directory.
std::string KeysDir(const std::string& data_dir);             // DATA/keys
std::string CoordinatorKeyBase(const std::string& data_dir);  // DATA/keys/coordinator
std::string AllowListPath(const std::string& data_dir);       // DATA/keys/allowed

struct AllowedKey {
  std::string key, name;
  int line = 0;  // 1-based line of the file
};
// Entries of an allow-list's text. Throws KeyError "<path>:<line>: ..." on a
// line that is neither an entry nor a comment, a bad name, or a key or name
// that appears twice.
std::vector<AllowedKey> ParseAllowList(const std::string& text, const std::string& path);
// A missing file is an empty list.
std::vector<AllowedKey> ReadAllowList(const std::string& path);
// A client name of an allow-list: 1..64 of [A-Za-z0-9._:@-]. "" when valid,
// else what is wrong.
std::string CheckClientName(const std::string& name);

}  // namespace matscan::jobs
