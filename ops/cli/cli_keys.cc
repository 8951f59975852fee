// matscan keys generate | allow | revoke | list: CURVE key pairs and the
// coordinator's allow-list of client keys (coordinator/curve.h,
// proto/PROTOCOL.md §11).

#include <sys/stat.h>

#include <cstdio>
#include <filesystem>

#include "coordinator/curve.h"
#include "ops/cli/cli.h"
#include "proto/message_io.h"

namespace matscan::cli {
namespace {

namespace fs = std::filesystem;

const char kHelp[] =
    "usage: matscan keys generate (--out PATH | --data DIR)\n"
    "       matscan keys allow --data DIR (--key Z85 | --pub FILE.pub) --name NAME\n"
    "       matscan keys revoke --data DIR NAME|KEY\n"
    "       matscan keys list --data DIR [--json]\n\n"
    "CURVE keys of the job system (proto/PROTOCOL.md section 11). Keys are ZeroMQ\n"
    "Z85 text, 40 characters; a key pair is PATH.key (the secret key, mode 0600)\n"
    "and PATH.pub (the public key), one line each.\n\n"
    "  generate --out PATH   a new key pair for a worker, rig agent or operator;\n"
    "                        prints the public key. Never overwrites a key.\n"
    "  generate --data DIR   the coordinator's key pair DIR/keys/coordinator.key/.pub,\n"
    "                        when it has none (else prints the existing public key).\n"
    "                        With it the coordinator speaks CURVE only and may bind\n"
    "                        other addresses than loopback.\n"
    "  allow                 lets a client key in: a line `<key> <name>` of\n"
    "                        DIR/keys/allowed (written atomically). A running\n"
    "                        coordinator re-reads it: no restart.\n"
    "  revoke NAME|KEY       removes that client; its next handshake is refused and\n"
    "                        a connection it has open is ignored from then on.\n"
    "  list                  the coordinator's public key and the allowed clients.\n\n"
    "  --name NAME           1..64 of letters, digits and . _ : @ -\n"
    "  --json                list as one JSON object\n\n"
    "examples:\n"
    "  matscan keys generate --data /var/lib/matscan\n"
    "  matscan keys generate --out worker-1            # worker-1.key, worker-1.pub\n"
    "  matscan keys allow --data /var/lib/matscan --pub worker-1.pub --name worker-1\n"
    "  matscan-worker --coordinator tcp://10.0.0.5:5600 \\\n"
    "      --server-key /var/lib/matscan/keys/coordinator.pub --key worker-1.key\n"
    "  matscan keys revoke --data /var/lib/matscan worker-1\n"
    "  matscan keys list --data /var/lib/matscan --json\n\n"
    "exit status: 0 done, 1 failure (a bad key or file, an unknown name, a duplicate),\n"
    "2 bad usage\n";

const char kAllowListHeader[] =
    "# Client keys the matscan coordinator lets in (matscan keys allow|revoke).\n"
    "# One `<Z85 public key> <name>` per line; lines starting with '#' are comments.\n";

// Fails (exit 1) on a key error, naming the file.
template <typename F>
auto Keyed(F&& f) {
  try {
    return f();
  } catch (const jobs::KeyError& e) {
    throw Failure(e.what());
  } catch (const MessageIoError& e) {
    throw Failure(e.what());
  }
}

std::string ExistingDataDir(Args& args) {
  const std::string data = args.Require("--data");
  if (!fs::is_directory(data)) throw Failure(data + ": not a directory (--data)");
  return data;
}

void MakeKeysDir(const std::string& data) {
  std::error_code ec;
  fs::create_directories(jobs::KeysDir(data), ec);
  if (ec) throw Failure(jobs::KeysDir(data) + ": cannot create (" + ec.message() + ")");
  ::chmod(jobs::KeysDir(data).c_str(), 0700);
}

// The allow-list's text (its header when it does not exist yet) and entries.
std::string AllowListText(const std::string& path, std::vector<jobs::AllowedKey>* entries) {
  return Keyed([&] {
    std::string text = fs::exists(path) ? ReadFileToString(path) : std::string(kAllowListHeader);
    *entries = jobs::ParseAllowList(text, path);
    return text;
  });
}

int Generate(Args& args) {
  const std::optional<std::string> out = args.Value("--out");
  const std::optional<std::string> data = args.Value("--data");
  args.Finish();
  if (out.has_value() == data.has_value()) throw UsageError("give one of --out PATH or --data DIR");
  if (data) {
    const std::string base = jobs::CoordinatorKeyBase(*data);
    if (fs::exists(base + ".key")) {
      const std::string pub =
          Keyed([&] { return jobs::PublicKeyOf(jobs::ReadKeyFile(base + ".key")); });
      std::fprintf(stderr, "matscan keys: %s.key exists; kept\n", base.c_str());
      std::printf("%s\n", pub.c_str());
      return 0;
    }
    MakeKeysDir(*data);
  }
  const std::string base = out ? *out : jobs::CoordinatorKeyBase(*data);
  if (out && (out->empty() || out->back() == '/'))
    throw UsageError("--out must name a file: PATH.key and PATH.pub");
  const jobs::KeyPair keys = Keyed([] { return jobs::GenerateKeyPair(); });
  Keyed([&] {
    jobs::WriteKeyPair(base, keys);
    return 0;
  });
  std::fprintf(stderr, "matscan keys: wrote %s.key (secret, 0600) and %s.pub\n", base.c_str(),
               base.c_str());
  std::printf("%s\n", keys.public_key.c_str());
  return 0;
}

int Allow(Args& args) {
  const std::string data = ExistingDataDir(args);
  const std::optional<std::string> key_flag = args.Value("--key");
  const std::optional<std::string> pub_file = args.Value("--pub");
  const std::string name = args.Require("--name");
  args.Finish();
  if (key_flag.has_value() == pub_file.has_value())
    throw UsageError("give one of --key Z85 or --pub FILE.pub");
  if (const std::string e = jobs::CheckClientName(name); !e.empty())
    throw Failure("--name '" + name + "' " + e);
  std::string key;
  if (key_flag) {
    key = *key_flag;
    if (!jobs::IsZ85Key(key))
      throw Failure("--key: '" + key + "' is not a CURVE public key (40 Z85 characters)");
  } else {
    key = Keyed([&] { return jobs::ReadKeyFile(*pub_file); });
  }
  const std::string path = jobs::AllowListPath(data);
  std::vector<jobs::AllowedKey> entries;
  std::string text = AllowListText(path, &entries);
  for (const jobs::AllowedKey& e : entries) {
    if (e.key == key)
      throw Failure(path + ": key " + key + " is already allowed as '" + e.name + "'");
    if (e.name == name)
      throw Failure(path + ": name '" + name + "' is already taken (line " +
                    std::to_string(e.line) + "); revoke it first");
  }
  if (!text.empty() && text.back() != '\n') text += '\n';
  text += key + " " + name + "\n";
  MakeKeysDir(data);
  Keyed([&] {
    WriteStringToFileAtomic(path, text);
    return 0;
  });
  std::printf("allowed %s %s\n", name.c_str(), key.c_str());
  return 0;
}

int Revoke(Args& args) {
  const std::string data = ExistingDataDir(args);
  const std::vector<std::string> words = args.Positionals();
  args.Finish();
  if (words.size() != 1) throw UsageError("revoke takes one NAME or KEY");
  const std::string path = jobs::AllowListPath(data);
  std::vector<jobs::AllowedKey> entries;
  const std::string text = AllowListText(path, &entries);
  const jobs::AllowedKey* gone = nullptr;
  for (const jobs::AllowedKey& e : entries) {
    if (e.name == words[0] || e.key == words[0]) gone = &e;
  }
  if (!gone) throw Failure(path + ": no client named or with key '" + words[0] + "'");
  std::string kept;
  size_t begin = 0;
  for (int line = 1; begin < text.size(); ++line) {
    size_t end = text.find('\n', begin);
    end = end == std::string::npos ? text.size() : end + 1;
    if (line != gone->line) kept += text.substr(begin, end - begin);
    begin = end;
  }
  Keyed([&] {
    WriteStringToFileAtomic(path, kept);
    return 0;
  });
  std::printf("revoked %s %s\n", gone->name.c_str(), gone->key.c_str());
  return 0;
}

int List(Args& args) {
  const std::string data = ExistingDataDir(args);
  const bool json = args.Flag("--json");
  args.Finish();
  const std::string pub_path = jobs::CoordinatorKeyBase(data) + ".pub";
  const std::string pub =
      fs::exists(pub_path) ? Keyed([&] { return jobs::ReadKeyFile(pub_path); }) : "";
  const std::vector<jobs::AllowedKey> entries =
      Keyed([&] { return jobs::ReadAllowList(jobs::AllowListPath(data)); });
  if (json) {
    std::printf("{\"coordinator_public_key\": %s, \"allowed\": [",
                pub.empty() ? "null" : JsonString(pub).c_str());
    for (size_t i = 0; i < entries.size(); ++i) {
      std::printf("%s{\"name\": %s, \"key\": %s}", i ? ", " : "",
                  JsonString(entries[i].name).c_str(), JsonString(entries[i].key).c_str());
    }
    std::printf("]}\n");
    return 0;
  }
  if (pub.empty()) {
    std::printf(
        "coordinator key: none (plaintext, loopback only; matscan keys generate --data %s)\n",
        data.c_str());
  } else {
    std::printf("coordinator key: %s\n", pub.c_str());
  }
  std::printf("allowed clients: %zu\n", entries.size());
  for (const jobs::AllowedKey& e : entries)
    std::printf("  %-20s %s\n", e.name.c_str(), e.key.c_str());
  return 0;
}

}  // namespace

int RunKeys(const std::vector<std::string>& argv) {
  if (argv.empty()) throw UsageError("which: generate, allow, revoke or list?");
  if (PrintHelpIfAsked(argv, kHelp)) return 0;
  const std::string what = argv[0];
  Args args(std::vector<std::string>(argv.begin() + 1, argv.end()));
  if (what == "generate") return Generate(args);
  if (what == "allow") return Allow(args);
  if (what == "revoke") return Revoke(args);
  if (what == "list") return List(args);
  throw UsageError("unknown keys command '" + what + "' (generate, allow, revoke, list)");
}

}  // namespace matscan::cli
