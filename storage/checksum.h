#pragma once
// Content checksums of stored files (spooled frames, uploaded captures).

#include <string>

namespace matscan {

// SHA-256 of `bytes` as 64 lowercase hex digits.
std::string Sha256Hex(const std::string& bytes);

}  // namespace matscan
