// huge_pages.hpp: asks the kernel to back a large buffer that has not been
// touched yet with transparent huge pages (Linux madvise(MADV_HUGEPAGE);
// elsewhere, or for small buffers, nothing). A one-shot whole-grid
// extraction first-touches tens of MB of output and scratch; at 4 KiB a page
// that is one page fault per 4 KiB, and the faults, not the zeroing, were most
// of its "fresh memory" penalty. Debian's default THP mode is "madvise", so
// without the advice every page is a small one.
#pragma once
#include <cstddef>
#include <vector>

namespace isostream {

// Advises the whole 4 KiB pages inside [data, data + bytes) when bytes is at
// least kHugePageAdviceBytes. Harmless on memory already touched (it only
// affects pages faulted in later) and on failure (ignored: it is advice).
inline constexpr std::size_t kHugePageAdviceBytes = std::size_t(4) << 20;
void advise_huge_pages(const void* data, std::size_t bytes);

// v.reserve(n), then the advice for its new storage when it had to grow.
template <class T, class A>
void reserve_advised(std::vector<T, A>& v, std::size_t n) {
  if (v.capacity() >= n) return;
  v.reserve(n);
  advise_huge_pages(v.data(), v.capacity() * sizeof(T));
}

}  // namespace isostream
