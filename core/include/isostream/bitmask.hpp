// bitmask.hpp: a dense bit set over grid samples (validity, classification).
// One bit per sample keeps a 512^3 mask at 16 MiB.
#pragma once
#include <cstddef>
#include <cstdint>
#include <vector>

namespace isostream {

class BitMask {
 public:
  BitMask() = default;
  explicit BitMask(std::size_t n, bool value = false) { assign(n, value); }
  void assign(std::size_t n, bool value) {
    n_ = n;
    words_.assign((n + 63) / 64, value ? ~std::uint64_t{0} : 0);
    trim();
  }
  std::size_t size() const { return n_; }
  bool get(std::size_t i) const { return (words_[i >> 6] >> (i & 63)) & 1u; }
  void set(std::size_t i, bool v) {
    const std::uint64_t bit = std::uint64_t{1} << (i & 63);
    if (v) words_[i >> 6] |= bit; else words_[i >> 6] &= ~bit;
  }
  std::size_t count() const {
    std::size_t c = 0;
    for (auto w : words_) c += static_cast<std::size_t>(__builtin_popcountll(w));
    return c;
  }
  // Bits [p, p + n) as one word, bit 0 = bit p; 1 <= n <= 64, p + n <= size().
  std::uint64_t bits(std::size_t p, int n) const {
    const std::size_t w = p >> 6;
    const int s = int(p & 63);
    std::uint64_t v = words_[w] >> s;
    if (s && s + n > 64) v |= words_[w + 1] << (64 - s);
    return n == 64 ? v : v & ((std::uint64_t{1} << n) - 1);
  }
  // Bits [p, p + n) set to the low n bits of v (bit 0 -> bit p), as bits()
  // reads them; 1 <= n <= 64, p + n <= size(). A run's writes in one or two
  // word operations instead of n single-bit ones.
  void set_bits(std::size_t p, int n, std::uint64_t v) {
    const std::uint64_t low = n == 64 ? ~std::uint64_t{0} : (std::uint64_t{1} << n) - 1;
    v &= low;
    const std::size_t w = p >> 6;
    const int s = int(p & 63);
    words_[w] = (words_[w] & ~(low << s)) | (v << s);
    if (s && s + n > 64) words_[w + 1] = (words_[w + 1] & ~(low >> (64 - s))) | (v >> (64 - s));
  }
  // True when bits [p, p + n) are all set (and lie inside the mask); a word
  // test per 64 bits, for checks over whole runs of samples.
  bool all_set(std::size_t p, std::size_t n) const {
    if (n == 0) return true;
    if (p + n > n_ || p + n < p) return false;
    const std::size_t end = p + n, w0 = p >> 6, w1 = (end - 1) >> 6;
    const std::uint64_t first = ~std::uint64_t{0} << (p & 63);
    const std::uint64_t last = end % 64 ? (std::uint64_t{1} << (end % 64)) - 1 : ~std::uint64_t{0};
    if (w0 == w1) return (words_[w0] & (first & last)) == (first & last);
    if ((words_[w0] & first) != first || (words_[w1] & last) != last) return false;
    for (std::size_t w = w0 + 1; w < w1; ++w)
      if (words_[w] != ~std::uint64_t{0}) return false;
    return true;
  }
  const std::vector<std::uint64_t>& words() const { return words_; }
  // Word-level writes for bulk construction; bits past size() must stay 0.
  std::vector<std::uint64_t>& words_mutable() { return words_; }
  bool operator==(const BitMask& o) const { return n_ == o.n_ && words_ == o.words_; }

 private:
  void trim() {
    if (n_ % 64 && !words_.empty()) words_.back() &= (std::uint64_t{1} << (n_ % 64)) - 1;
  }
  std::size_t n_ = 0;
  std::vector<std::uint64_t> words_;
};

}  // namespace isostream
