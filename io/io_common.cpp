// Shared pieces of the mesh I/O: whole-file reading, gzip decompression, number scanning and
// formatting, the output buffer, and the welding used by the STL reader.

#include <fast_float/fast_float.h>
#include <fcntl.h>
#include <libdeflate.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <charconv>
#include <cmath>
#include <limits>

#include "io_detail.hpp"

namespace meshcvd::detail {

// ---- ByteBuffer ----

ByteBuffer::ByteBuffer(std::size_t capacity) {
    if (!reserve(capacity)) throw std::bad_alloc();
}

ByteBuffer& ByteBuffer::operator=(ByteBuffer&& o) noexcept {
    if (this != &o) {
        std::free(data_);
        data_ = o.data_;
        size_ = o.size_;
        capacity_ = o.capacity_;
        o.data_ = nullptr;
        o.size_ = o.capacity_ = 0;
    }
    return *this;
}

bool ByteBuffer::reserve(std::size_t n) {
    if (n <= capacity_ && data_) return true;
    void* p = std::realloc(data_, n == 0 ? 1 : n);
    if (!p) return false;
    data_ = static_cast<char*>(p);
    advise_huge(data_, n);
    capacity_ = n;
    return true;
}

void advise_huge(const void* p, std::size_t bytes) {
#ifdef MADV_HUGEPAGE
    constexpr std::uintptr_t kHuge = std::uintptr_t(2) << 20;
    if (bytes < 2 * kHuge) return;
    std::uintptr_t b = (reinterpret_cast<std::uintptr_t>(p) + kHuge - 1) & ~(kHuge - 1);
    std::uintptr_t e = (reinterpret_cast<std::uintptr_t>(p) + bytes) & ~(kHuge - 1);
    if (e > b) (void)::madvise(reinterpret_cast<void*>(b), e - b, MADV_HUGEPAGE);  // advice only
#else
    (void)p;
    (void)bytes;
#endif
}

// ---- reading whole files ----

namespace {

struct Fd {
    int fd = -1;
    ~Fd() {
        if (fd >= 0) ::close(fd);
    }
};

std::string errno_text(int e) {
    return std::string(std::strerror(e));
}

}  // namespace

ByteBuffer read_file_bytes(const std::string& path) {
    Fd f;
    f.fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
    if (f.fd < 0) {
        int e = errno;
        if (e == ENOENT) throw InputError(path, "no such file");
        throw InputError(path, "cannot open: " + errno_text(e));
    }
    struct stat st {};
    if (::fstat(f.fd, &st) != 0) throw InputError(path, "cannot stat: " + errno_text(errno));
    if (S_ISDIR(st.st_mode)) throw InputError(path, "is a directory, not a mesh file");

    // Regular files: one allocation of the exact size, then read() until done. Others (pipes,
    // devices) report no useful size: grow geometrically until end of file.
    std::size_t expected = S_ISREG(st.st_mode) ? static_cast<std::size_t>(st.st_size) : 0;
    ByteBuffer buf;
    if (!buf.reserve(expected + 1)) throw InputError(path, "out of memory reading the file");
    std::size_t n = 0;
    for (;;) {
        if (n == buf.capacity()) {
            std::size_t grow = buf.capacity() < (1u << 16) ? (1u << 16) : buf.capacity();
            if (!buf.reserve(buf.capacity() + grow)) throw InputError(path, "out of memory reading the file");
        }
        ssize_t r = ::read(f.fd, buf.data() + n, buf.capacity() - n);
        if (r < 0) {
            if (errno == EINTR) continue;
            throw InputError(path, "read error: " + errno_text(errno), byte_pos(n));
        }
        if (r == 0) break;
        n += static_cast<std::size_t>(r);
    }
    buf.set_size(n);
    return buf;
}

// ---- gzip ----

bool has_gzip_magic(const char* data, std::size_t size) {
    return size >= 2 && static_cast<unsigned char>(data[0]) == 0x1f &&
           static_cast<unsigned char>(data[1]) == 0x8b;
}

bool has_gz_extension(const std::string& path) {
    if (path.size() < 3) return false;
    const char* e = path.data() + path.size() - 3;
    return e[0] == '.' && (e[1] == 'g' || e[1] == 'G') && (e[2] == 'z' || e[2] == 'Z');
}

namespace {

struct Decompressor {
    libdeflate_decompressor* d = libdeflate_alloc_decompressor();
    ~Decompressor() {
        if (d) libdeflate_free_decompressor(d);
    }
};

}  // namespace

ByteBuffer gunzip(const char* data, std::size_t size, const std::string& name) {
    // libdeflate decompresses a whole buffer at once (about twice zlib's speed), but needs the output
    // size up front. The trailer's ISIZE is the size mod 2^32 of the last member only, so it is
    // merely a first guess; on "insufficient space" the buffer grows and the member is redone.
    // Deflate cannot expand more than 1032:1, which bounds every allocation by the input size.
    constexpr std::size_t kMaxRatio = 1032;
    constexpr std::size_t kMinMember = 18;  // 10-byte header + empty deflate block + 8-byte trailer
    if (size < kMinMember || !has_gzip_magic(data, size))
        throw InputError(name, size < kMinMember ? "truncated gzip file" : "not a gzip file (bad magic)",
                         byte_pos(0));
    const std::size_t limit = (size > (std::numeric_limits<std::size_t>::max() - 65536) / kMaxRatio)
                                  ? std::numeric_limits<std::size_t>::max()
                                  : size * kMaxRatio + 65536;
    const auto* t = reinterpret_cast<const unsigned char*>(data + size - 4);
    std::size_t isize =
        std::size_t(t[0]) | std::size_t(t[1]) << 8 | std::size_t(t[2]) << 16 | std::size_t(t[3]) << 24;
    std::size_t guess = std::min(std::max<std::size_t>(isize, 64), limit);

    Decompressor dec;
    if (!dec.d) throw InputError(name, "out of memory (gzip decompressor)");
    ByteBuffer out;
    if (!out.reserve(guess)) throw InputError(name, "out of memory decompressing");
    std::size_t in_pos = 0, out_pos = 0, members = 0;
    while (in_pos < size) {
        if (!has_gzip_magic(data + in_pos, size - in_pos) || size - in_pos < kMinMember) {
            throw InputError(
                name,
                members == 0 ? "not a gzip file (bad magic)" : "garbage after the end of the compressed data",
                byte_pos(in_pos));
        }
        for (;;) {
            std::size_t in_used = 0, out_made = 0;
            libdeflate_result r =
                libdeflate_gzip_decompress_ex(dec.d, data + in_pos, size - in_pos, out.data() + out_pos,
                                              out.capacity() - out_pos, &in_used, &out_made);
            if (r == LIBDEFLATE_SUCCESS) {
                in_pos += in_used;
                out_pos += out_made;
                break;
            }
            if (r != LIBDEFLATE_INSUFFICIENT_SPACE || out.capacity() >= limit)
                throw InputError(name, "corrupt or truncated gzip data",
                                 "gzip member at " + byte_pos(in_pos));
            std::size_t cap = out.capacity();
            std::size_t want = cap > limit / 2 ? limit : std::max(cap * 2, cap + (std::size_t(1) << 20));
            if (!out.reserve(want)) throw InputError(name, "out of memory decompressing");
        }
        ++members;
    }
    out.set_size(out_pos);
    return out;
}

// ---- ascii numbers ----

std::string line_pos(std::size_t line) {
    return "line " + std::to_string(line);
}
std::string byte_pos(std::size_t offset) {
    return "byte " + std::to_string(offset);
}

std::string quote(const char* b, const char* e) {
    std::string s = "'";
    std::size_t n = static_cast<std::size_t>(e - b);
    for (std::size_t i = 0; i < n && i < 40; ++i) {
        unsigned char c = static_cast<unsigned char>(b[i]);
        s += (c >= 32 && c < 127) ? static_cast<char>(c) : '?';
    }
    if (n > 40) s += "...";
    return s + "'";
}

// ---- output ----

OutBuffer::OutBuffer(Sink& sink, std::size_t capacity)
    : sink_(sink), buf_(new char[capacity]), capacity_(capacity) {}

OutBuffer::~OutBuffer() {
    delete[] buf_;
}

void OutBuffer::flush() {
    if (size_ > 0) sink_.write(buf_, size_);
    size_ = 0;
}

void OutBuffer::put(const char* s, std::size_t n) {
    while (n > 0) {
        if (size_ == capacity_) flush();
        std::size_t k = std::min(n, capacity_ - size_);
        std::memcpy(buf_ + size_, s, k);
        size_ += k;
        s += k;
        n -= k;
    }
}

char* format_float(char* p, float v) {
    // Shortest round-trip form (C++17 [charconv]): reading it back with a correctly rounding float
    // parser (fast_float) gives the same bits, which is what makes ascii round trips exact.
    auto r = std::to_chars(p, p + 24, v);
    return r.ptr;
}

char* format_uint(char* p, uint64_t v) {
    return std::to_chars(p, p + 24, v).ptr;
}

// ---- welding ----

namespace {

inline uint32_t float_key(float f) {
    if (f == 0.0f) f = 0.0f;  // -0 and +0 are the same position
    uint32_t u;
    std::memcpy(&u, &f, 4);
    return u;
}

inline uint64_t mix(uint64_t h) {
    h ^= h >> 33;
    h *= 0xff51afd7ed558ccdULL;
    h ^= h >> 33;
    h *= 0xc4ceb9fe1a85ec53ULL;
    h ^= h >> 33;
    return h;
}

}  // namespace

Mesh weld_soup(const float* corners, std::size_t num_triangles) {
    // Open addressing with the key stored in the slot (one cache line a probe). Sized for the usual
    // 6 corners a vertex at load <= 1/2, doubled when fuller.
    struct Slot {
        uint32_t k[3];
        uint32_t id;
    };
    Mesh m;
    const std::size_t n = num_triangles * 3;
    std::size_t cap = 1024;
    while (cap < n / 3) cap <<= 1;
    std::vector<Slot> table;
    auto fresh = [&](std::size_t c) {
        std::vector<Slot>().swap(table);
        reserve_huge(table, c);
        table.assign(c, Slot{{0, 0, 0}, kInvalid});
    };
    fresh(cap);
    auto hash = [](const uint32_t* k) {
        return mix((uint64_t(k[0]) * 0x9e3779b97f4a7c15ULL) ^ (uint64_t(k[1]) << 21) ^
                   (uint64_t(k[2]) * 0xbf58476d1ce4e5b9ULL));
    };
    reserve_huge(m.positions, n);  // room for n / 3 vertices, twice the usual count
    reserve_huge(m.triangles, n);
    m.triangles.resize(n);
    std::size_t mask = cap - 1, used = 0;
    for (std::size_t c = 0; c < n; ++c) {
        const float* q = corners + 3 * c;
        const uint32_t key[3] = {float_key(q[0]), float_key(q[1]), float_key(q[2])};
        std::size_t h = hash(key) & mask;
        for (;;) {
            Slot& s = table[h];
            if (s.id == kInvalid) {
                s = Slot{{key[0], key[1], key[2]}, static_cast<uint32_t>(used)};
                m.triangles[c] = static_cast<uint32_t>(used++);
                m.positions.insert(m.positions.end(), q, q + 3);
                break;
            }
            if (s.k[0] == key[0] && s.k[1] == key[1] && s.k[2] == key[2]) {
                m.triangles[c] = s.id;
                break;
            }
            h = (h + 1) & mask;
        }
        if (2 * used > cap) {  // rehash into twice the slots; ids are unchanged
            std::vector<Slot> old;
            old.swap(table);
            cap *= 2;
            mask = cap - 1;
            fresh(cap);
            for (const Slot& s : old) {
                if (s.id == kInvalid) continue;
                std::size_t g = hash(s.k) & mask;
                while (table[g].id != kInvalid) g = (g + 1) & mask;
                table[g] = s;
            }
        }
    }
    m.positions.shrink_to_fit();
    return m;
}

std::vector<float> to_soup(const Mesh& mesh) {
    std::vector<float> s(mesh.triangles.size() * 3);
    for (std::size_t c = 0; c < mesh.triangles.size(); ++c) {
        const float* p = mesh.positions.data() + 3 * std::size_t(mesh.triangles[c]);
        s[3 * c] = p[0];
        s[3 * c + 1] = p[1];
        s[3 * c + 2] = p[2];
    }
    return s;
}

}  // namespace meshcvd::detail
