// Minimal reader for numpy .npz archives of float64 arrays (tests only).
//
// Supports what numpy.savez writes: a zip of *stored* (uncompressed) members, each a .npy file
// with dtype '<f8', in C or Fortran order (NKFB22's data.npz has Fortran-ordered X, Y, X_test,
// Y_test). Zip64 size fields are honoured, and every member's CRC-32 is checked, so a
// truncated or corrupted file fails loudly instead of feeding garbage to a test.
#pragma once

#include <array>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <iterator>
#include <map>
#include <stdexcept>
#include <string>
#include <vector>

namespace pinnpid::test_support {

struct NpyArray {
  std::vector<std::size_t> shape;
  std::vector<double> values;  // C (row-major) order, whatever the order in the file

  std::size_t rows() const { return shape.empty() ? 1 : shape[0]; }
  std::size_t cols() const {
    std::size_t n = 1;
    for (std::size_t d = 1; d < shape.size(); ++d) n *= shape[d];
    return n;
  }
  double operator()(std::size_t row, std::size_t col) const { return values[row * cols() + col]; }
  double operator[](std::size_t index) const { return values[index]; }
};

namespace npz_detail {

[[noreturn]] inline void fail(const std::string& what) {
  throw std::runtime_error("npz reader: " + what);
}

inline std::uint32_t crc32(const unsigned char* data, std::size_t size) {
  static const std::array<std::uint32_t, 256> table = [] {
    std::array<std::uint32_t, 256> t{};
    for (std::uint32_t i = 0; i < 256; ++i) {
      std::uint32_t c = i;
      for (int k = 0; k < 8; ++k) c = (c & 1u) ? 0xEDB88320u ^ (c >> 1) : c >> 1;
      t[i] = c;
    }
    return t;
  }();
  std::uint32_t crc = 0xFFFFFFFFu;
  for (std::size_t i = 0; i < size; ++i) crc = table[(crc ^ data[i]) & 0xFFu] ^ (crc >> 8);
  return crc ^ 0xFFFFFFFFu;
}

inline std::uint64_t read_le(const unsigned char* p, int bytes) {
  std::uint64_t value = 0;
  for (int i = bytes - 1; i >= 0; --i) value = (value << 8) | p[i];
  return value;
}

// The value of `key` in the npy header dict, e.g. "'<f8'", "False", "(20480, 7)".
inline std::string header_field(const std::string& header, const std::string& key,
                                const std::string& member) {
  const std::string quoted = "'" + key + "':";
  const std::size_t at = header.find(quoted);
  if (at == std::string::npos) fail(member + ": npy header has no " + key + ": " + header);
  std::size_t begin = header.find_first_not_of(' ', at + quoted.size());
  std::size_t end = begin;
  if (header[begin] == '(') {
    end = header.find(')', begin);
    if (end == std::string::npos) fail(member + ": malformed shape in " + header);
    ++end;
  } else if (header[begin] == '\'') {
    end = header.find('\'', begin + 1);
    if (end == std::string::npos) fail(member + ": malformed string in " + header);
    ++end;
  } else {
    end = header.find_first_of(",}", begin);
  }
  return header.substr(begin, end - begin);
}

inline NpyArray parse_npy(const unsigned char* data, std::size_t size, const std::string& member) {
  static const unsigned char kMagic[6] = {0x93, 'N', 'U', 'M', 'P', 'Y'};
  if (size < 10 || std::memcmp(data, kMagic, 6) != 0) fail(member + ": not an .npy file");
  const int major = data[6];
  std::size_t header_length = 0, header_start = 0;
  if (major == 1) {
    header_length = read_le(data + 8, 2);
    header_start = 10;
  } else if (major == 2 || major == 3) {
    if (size < 12) fail(member + ": truncated npy header");
    header_length = read_le(data + 8, 4);
    header_start = 12;
  } else {
    fail(member + ": unsupported npy version " + std::to_string(major));
  }
  if (header_start + header_length > size) fail(member + ": truncated npy header");
  const std::string header(reinterpret_cast<const char*>(data + header_start), header_length);

  const std::string descr = header_field(header, "descr", member);
  if (descr != "'<f8'") fail(member + ": dtype " + descr + " is not '<f8' (float64)");
  const std::string order = header_field(header, "fortran_order", member);
  if (order != "True" && order != "False") fail(member + ": bad fortran_order " + order);
  const bool fortran = order == "True";

  NpyArray array;
  const std::string shape = header_field(header, "shape", member);
  std::size_t count = 1;
  for (std::size_t pos = 1; pos < shape.size();) {
    const std::size_t digit = shape.find_first_of("0123456789", pos);
    if (digit == std::string::npos) break;
    std::size_t after = digit;
    const unsigned long long extent = std::stoull(shape.substr(digit), &after);
    array.shape.push_back(static_cast<std::size_t>(extent));
    count *= static_cast<std::size_t>(extent);
    pos = digit + after;
  }

  const std::size_t payload = header_start + header_length;
  if (size - payload != count * sizeof(double)) {
    fail(member + ": payload has " + std::to_string(size - payload) + " bytes, shape " + shape +
         " needs " + std::to_string(count * sizeof(double)));
  }
  std::vector<double> raw(count);
  std::memcpy(raw.data(), data + payload, count * sizeof(double));  // host is little-endian
  if (!fortran || array.shape.size() < 2) {
    array.values = std::move(raw);
    return array;
  }
  // Fortran order: the first index varies fastest. Reorder to C order.
  array.values.resize(count);
  const std::size_t dims = array.shape.size();
  std::vector<std::size_t> index(dims, 0);
  for (std::size_t f = 0; f < count; ++f) {
    std::size_t c = 0;
    for (std::size_t d = 0; d < dims; ++d) c = c * array.shape[d] + index[d];
    array.values[c] = raw[f];
    for (std::size_t d = 0; d < dims; ++d) {
      if (++index[d] < array.shape[d]) break;
      index[d] = 0;
    }
  }
  return array;
}

}  // namespace npz_detail

// All members of the archive, keyed by name without ".npy". Throws std::runtime_error.
inline std::map<std::string, NpyArray> read_npz(const std::string& path) {
  using npz_detail::fail;
  using npz_detail::read_le;
  {
    const std::uint16_t probe = 1;
    unsigned char first = 0;
    std::memcpy(&first, &probe, 1);
    if (first != 1) fail("big-endian hosts are not supported");
  }
  std::ifstream file(path, std::ios::binary);
  if (!file) fail("cannot open " + path);
  const std::vector<unsigned char> bytes((std::istreambuf_iterator<char>(file)),
                                         std::istreambuf_iterator<char>());
  std::map<std::string, NpyArray> arrays;
  std::size_t pos = 0;
  while (pos + 4 <= bytes.size() && read_le(&bytes[pos], 4) == 0x04034b50u) {
    if (pos + 30 > bytes.size()) fail(path + ": truncated zip local header");
    const unsigned char* h = &bytes[pos];
    const auto flags = read_le(h + 6, 2);
    const auto method = read_le(h + 8, 2);
    const auto crc = static_cast<std::uint32_t>(read_le(h + 14, 4));
    std::uint64_t compressed = read_le(h + 18, 4);
    std::uint64_t uncompressed = read_le(h + 22, 4);
    const std::size_t name_length = read_le(h + 26, 2);
    const std::size_t extra_length = read_le(h + 28, 2);
    if (pos + 30 + name_length + extra_length > bytes.size()) fail(path + ": truncated zip");
    std::string name(reinterpret_cast<const char*>(h + 30), name_length);
    if (method != 0) fail(path + ": member " + name + " is compressed (only stored is read)");
    if (flags & 0x8u) fail(path + ": member " + name + " uses a data descriptor");
    // Zip64: 0xFFFFFFFF sizes live in extra field 0x0001 (uncompressed, then compressed).
    const unsigned char* extra = h + 30 + name_length;
    for (std::size_t e = 0; e + 4 <= extra_length;) {
      const auto id = read_le(extra + e, 2);
      const std::size_t length = read_le(extra + e + 2, 2);
      if (id == 0x0001) {
        std::size_t field = e + 4;
        if (uncompressed == 0xFFFFFFFFu && field + 8 <= e + 4 + length) {
          uncompressed = read_le(extra + field, 8);
          field += 8;
        }
        if (compressed == 0xFFFFFFFFu && field + 8 <= e + 4 + length) {
          compressed = read_le(extra + field, 8);
        }
      }
      e += 4 + length;
    }
    if (compressed != uncompressed) fail(path + ": member " + name + " has inconsistent sizes");
    const std::size_t data_start = pos + 30 + name_length + extra_length;
    if (data_start + compressed > bytes.size()) fail(path + ": member " + name + " truncated");
    const unsigned char* data = &bytes[data_start];
    const auto size = static_cast<std::size_t>(compressed);
    if (npz_detail::crc32(data, size) != crc) fail(path + ": CRC mismatch in member " + name);
    if (name.size() > 4 && name.compare(name.size() - 4, 4, ".npy") == 0) {
      name.resize(name.size() - 4);
    }
    arrays.emplace(name, npz_detail::parse_npy(data, size, name));
    pos = data_start + size;
  }
  if (arrays.empty()) fail(path + " holds no zip members");
  return arrays;
}

}  // namespace pinnpid::test_support
