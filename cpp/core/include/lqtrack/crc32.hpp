// CRC-32 as zlib computes it (reflected polynomial 0xEDB88320, initial and final XOR
// 0xFFFFFFFF), so a file sealed by Python's zlib.crc32 checks here bit for bit.
#pragma once

#include <cstddef>
#include <cstdint>

namespace lqtrack {

// Continues a running CRC: crc32_update(crc32_update(0, a, na), b, nb) == crc32 of a then b,
// the same chaining as zlib.crc32(b, zlib.crc32(a)). Start with crc = 0.
std::uint32_t crc32_update(std::uint32_t crc, const std::uint8_t* data, std::size_t size);

}  // namespace lqtrack
