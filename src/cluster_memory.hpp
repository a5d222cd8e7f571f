#pragma once
// Large scratch and result arrays backed by transparent huge pages where the kernel offers them
// (THP in "madvise" mode): first touch of fresh 4 KiB pages costs ~6 ms per MB on the target
// machine (a VM), against ~0.5 ms per MB with 2 MiB pages, which dominates an O(n) stage.

#include <cstddef>
#include <cstdint>
#include <vector>

#if defined(__linux__)
#include <sys/mman.h>
#endif

namespace meshcvd {

/// Resizes `v` to n elements set to `value`, advising huge pages for the new storage before it is
/// touched. Same result as v.assign(n, value); only the speed differs.
template <class T>
void huge_assign(std::vector<T>& v, std::size_t n, const T& value = T()) {
#if defined(__linux__) && defined(MADV_HUGEPAGE)
    constexpr std::size_t kHuge = std::size_t(2) << 20;
    if (n * sizeof(T) >= 2 * kHuge && v.capacity() < n) {
        std::vector<T>().swap(v);
        v.reserve(n);
        const auto b = reinterpret_cast<std::uintptr_t>(v.data());
        const auto e = b + n * sizeof(T);
        const auto ab = (b + kHuge - 1) & ~(kHuge - 1);
        if (e > ab) madvise(reinterpret_cast<void*>(ab), e - ab, MADV_HUGEPAGE);
    }
#endif
    v.assign(n, value);
}

/// Empties `v` and reserves room for n elements, advising huge pages; pages are only touched (and
/// paid for) as elements are pushed.
template <class T>
void huge_reserve(std::vector<T>& v, std::size_t n) {
    v.clear();
#if defined(__linux__) && defined(MADV_HUGEPAGE)
    constexpr std::size_t kHuge = std::size_t(2) << 20;
    if (n * sizeof(T) >= 2 * kHuge && v.capacity() < n) {
        std::vector<T>().swap(v);
        v.reserve(n);
        const auto b = reinterpret_cast<std::uintptr_t>(v.data());
        const auto e = b + n * sizeof(T);
        const auto ab = (b + kHuge - 1) & ~(kHuge - 1);
        if (e > ab) madvise(reinterpret_cast<void*>(ab), e - ab, MADV_HUGEPAGE);
        return;
    }
#endif
    v.reserve(n);
}

}  // namespace meshcvd
