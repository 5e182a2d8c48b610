// cache_line.hpp: keeping values that different threads write off each
// other's cache lines.
#pragma once
#include <cstddef>

namespace isostream {

// Results that workers build side by side in one array (a mesh per slab or
// per brick, counters per slab) must not share a cache line: a worker
// appending to its element rewrites the element's vector ends, and if the
// neighbouring element, which another worker is writing, sits on the same
// line, the line moves between the cores on every append (false sharing).
// Whether it did depended only on where the heap had put the array: the same
// two-thread slab sweep of Marschner-Lobb 256^3 took 13.4 or 22.4 ms (median)
// for two such arrays in one process.
//
// Such arrays hold OwnLines<T>: a T (it converts to T& wherever one is
// expected) that starts a cache line and fills whole lines. Only they pay for
// the alignment; the types stay plain. With Mesh itself aligned, everything
// holding a mesh was an over-aligned allocation (every BrickChange, every
// store of meshes), and the daemon's one-brick frame read 21/20/20 % for its
// estimation share against 18/19/18 % in three alternating runs: within
// this VM's noise, but nothing needed those allocations aligned.
inline constexpr std::size_t kCacheLineBytes = 64;
template <class T>
struct alignas(kCacheLineBytes) OwnLines : T {};

}  // namespace isostream
