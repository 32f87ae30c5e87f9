// WeightFileError: every rejection of weight data (from a file or from memory), with a code per
// kind of defect. Setup-time only: the real-time path never throws.
#pragma once

#include <stdexcept>
#include <string>

namespace pinnpid {

enum class WeightFileErrorCode : int {
  kCannotOpen,             // the file cannot be opened or read
  kCannotWrite,            // the file cannot be created or written
  kBadMagic,               // the first line is not the format's magic
  kUnsupportedVersion,     // a format version this reader does not know
  kTruncated,              // the file ends before its checksum line
  kMalformed,              // a line, field, number or size that breaks the format or its rules
  kChecksumMismatch,       // the content does not hash to the stored checksum
  kNonFiniteWeight,        // a weight, bias, offset or scale is NaN or infinite
  kUnsupportedActivation,  // an activation other than tanh
  kSizeMismatch,           // the layer sizes differ from what the target network type has
  kTestVectorFailed,       // the network does not reproduce the stored test vector
};

inline const char* to_string(WeightFileErrorCode code) noexcept {
  switch (code) {
    case WeightFileErrorCode::kCannotOpen: return "cannot open";
    case WeightFileErrorCode::kCannotWrite: return "cannot write";
    case WeightFileErrorCode::kBadMagic: return "bad magic";
    case WeightFileErrorCode::kUnsupportedVersion: return "unsupported version";
    case WeightFileErrorCode::kTruncated: return "truncated";
    case WeightFileErrorCode::kMalformed: return "malformed";
    case WeightFileErrorCode::kChecksumMismatch: return "checksum mismatch";
    case WeightFileErrorCode::kNonFiniteWeight: return "non-finite weight";
    case WeightFileErrorCode::kUnsupportedActivation: return "unsupported activation";
    case WeightFileErrorCode::kSizeMismatch: return "size mismatch";
    case WeightFileErrorCode::kTestVectorFailed: return "test vector failed";
  }
  return "unknown";
}

// Every rejection of weight data, from a file or from memory. what() is
// "<kind>: <precise description>", e.g. "malformed: line 14: field 'input_scale': expected 7
// numbers, got 6".
class WeightFileError : public std::runtime_error {
 public:
  WeightFileError(WeightFileErrorCode code, const std::string& detail)
      : std::runtime_error(std::string(to_string(code)) + ": " + detail), code_(code), detail_(detail) {}
  WeightFileErrorCode code() const noexcept { return code_; }
  // The description without the "<kind>: " prefix.
  const std::string& detail() const noexcept { return detail_; }

 private:
  WeightFileErrorCode code_;
  std::string detail_;
};

}  // namespace pinnpid
