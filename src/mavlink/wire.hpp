// Little-endian field access for MAVLink payloads: MAVLink is little-endian on the wire whatever
// the host is. memcpy keeps every access aligned-safe; the byte swap compiles away on LE hosts.
#pragma once

#include <algorithm>
#include <array>
#include <bit>
#include <cstdint>
#include <cstring>
#include <type_traits>

namespace orthonav::mavlink::wire {

template <class T>
inline T byteswap_if_big(T v) {
  static_assert(std::is_trivially_copyable_v<T>);
  if constexpr (std::endian::native == std::endian::big && sizeof(T) > 1) {
    std::array<uint8_t, sizeof(T)> b;
    std::memcpy(b.data(), &v, sizeof(T));
    std::reverse(b.begin(), b.end());
    std::memcpy(&v, b.data(), sizeof(T));
  }
  return v;
}

template <class T>
inline void put(uint8_t* p, T v) {
  v = byteswap_if_big(v);
  std::memcpy(p, &v, sizeof(T));
}

template <class T>
inline void get(const uint8_t* p, T& v) {
  std::memcpy(&v, p, sizeof(T));
  v = byteswap_if_big(v);
}

template <class T>
inline T get(const uint8_t* p) {
  T v;
  get(p, v);
  return v;
}

template <class T, std::size_t N>
inline void put_array(uint8_t* p, const std::array<T, N>& a) {
  for (std::size_t i = 0; i < N; ++i) put(p + i * sizeof(T), a[i]);
}

template <class T, std::size_t N>
inline void get_array(const uint8_t* p, std::array<T, N>& a) {
  for (std::size_t i = 0; i < N; ++i) get(p + i * sizeof(T), a[i]);
}

}  // namespace orthonav::mavlink::wire
