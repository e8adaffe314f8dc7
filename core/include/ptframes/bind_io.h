// ptframes — the bind-data format: one versioned, checksummed binary blob. The CLI's .ptfb files
// and the Blender modifier's .blend data are this blob.
//
// Layout (little-endian): header {magic "PTFB", u32 format version, u32 header size, u32 flags,
// u64 payload size, u32 CRC-32 of the payload, u32 reserved} then the payload: counts, options,
// rest cage (topology, sharpness, positions), rest skin, per-vertex locations and weights, and the
// optional skin faces. Per skin vertex the payload holds 32 bytes (location 12, rest position 12,
// weights 8), plus the skin faces when they were given (the Blender modifier stores none).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "ptframes/bind_table.h"

namespace ptf {

/// Current format version written by serialize_bind_table. Readers accept versions 1..this.
/// 2: the cage's crease method, triangle rule and holes, boundary rule None (version 1 files
/// load, with OpenSubdiv's default rules).
constexpr uint32_t kBindFormatVersion = 2;

std::vector<uint8_t> serialize_bind_table(const BindTable& table);

/// The same blob written into memory the caller owns, for hosts that keep bind data in their own
/// allocations (Blender's): one copy of the binding fewer than serializing and copying.
///   out  serialized_size(table) bytes
void serialize_bind_table(const BindTable& table, uint8_t* out);
/// Bytes serialize_bind_table writes for `table`.
size_t serialized_size(const BindTable& table);

/// Parses and validates a blob. Throws ptf::Error: BindDataTruncated, BindDataCorrupt (magic,
/// checksum, inconsistent sizes or values), BindDataVersion (written by a newer ptframes).
///   data, size  the blob
BindTable deserialize_bind_table(const uint8_t* data, size_t size);

/// The format version a blob was written in (its header's), 1..kBindFormatVersion; throws
/// ptf::Error like deserialize_bind_table when the header is truncated, not bind data, or newer.
uint32_t bind_data_version(const uint8_t* data, size_t size);

/// File variants. save writes to a temporary file in the same folder and renames it over `path`, so
/// an interrupted or failed save leaves no partial file. Throw ptf::Error(Io) on I/O failure.
/// load's `version`, when given, receives the file's format version.
void save_bind_table(const BindTable& table, const std::string& path);
BindTable load_bind_table(const std::string& path, uint32_t* version = nullptr);

}  // namespace ptf
