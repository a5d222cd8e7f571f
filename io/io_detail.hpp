#pragma once
// Internals shared by the format readers and writers in io/. Not part of the public API (tests may
// include it to reach the welding and gzip helpers).

#include <fast_float/fast_float.h>

#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <string>
#include <system_error>
#include <vector>

#include "meshcvd/error.hpp"
#include "meshcvd/io.hpp"
#include "meshcvd/mesh.hpp"

namespace meshcvd::detail {

/// A malloc'ed byte buffer that is not zero-filled on allocation (a whole file is read into it).
class ByteBuffer {
public:
    ByteBuffer() = default;
    explicit ByteBuffer(std::size_t capacity);
    ~ByteBuffer() { std::free(data_); }
    ByteBuffer(ByteBuffer&& o) noexcept : data_(o.data_), size_(o.size_), capacity_(o.capacity_) {
        o.data_ = nullptr;
        o.size_ = o.capacity_ = 0;
    }
    ByteBuffer& operator=(ByteBuffer&& o) noexcept;
    ByteBuffer(const ByteBuffer&) = delete;
    ByteBuffer& operator=(const ByteBuffer&) = delete;

    char* data() { return data_; }
    const char* data() const { return data_; }
    std::size_t size() const { return size_; }
    std::size_t capacity() const { return capacity_; }
    void set_size(std::size_t n) { size_ = n; }
    /// Grows the allocation to at least `n` bytes, keeping the contents; false if out of memory.
    bool reserve(std::size_t n);

private:
    char* data_ = nullptr;
    std::size_t size_ = 0, capacity_ = 0;
};

/// Asks the kernel to back [p, p + bytes) with transparent huge pages, before it is first touched:
/// page faults are costly (in VMs especially) and a 100 MB buffer takes 25,000 of them in 4 KB pages.
void advise_huge(const void* p, std::size_t bytes);

/// reserve() on a vector, then advise_huge() on its storage when large.
template <typename T>
void reserve_huge(std::vector<T>& v, std::size_t n) {
    v.reserve(n);
    advise_huge(v.data(), v.capacity() * sizeof(T));
}

/// The whole content of a file (regular file, pipe or device). Throws InputError.
ByteBuffer read_file_bytes(const std::string& path);

bool has_gzip_magic(const char* data, std::size_t size);
/// True when the name ends in ".gz" (case-insensitive).
bool has_gz_extension(const std::string& path);
/// Decompresses a whole gzip file (all members, RFC 1952 2.2) with libdeflate. Throws InputError.
ByteBuffer gunzip(const char* data, std::size_t size, const std::string& name);

// One parser per format, on decompressed bytes. Each returns a validated mesh (finite positions,
// indices in range, at least one triangle) or throws InputError.
Mesh parse_ply(const char* data, std::size_t size, const std::string& name);
Mesh parse_obj(const char* data, std::size_t size, const std::string& name);
Mesh parse_off(const char* data, std::size_t size, const std::string& name);
Mesh parse_stl(const char* data, std::size_t size, const std::string& name);

/// Turns a triangle soup (9 floats a triangle) into an indexed mesh by merging corners with exactly
/// equal coordinates (+0 and -0 count as equal); vertices are numbered in order of first appearance.
/// This is what reading an STL file does.
Mesh weld_soup(const float* corners, std::size_t num_triangles);

/// The triangle soup of a mesh (9 floats a triangle), e.g. to compare a mesh with its STL round trip.
std::vector<float> to_soup(const Mesh& mesh);

// ---- ascii scanning helpers (bounds-checked: input buffers carry no terminator) ----

inline bool is_blank(char c) {
    return c == ' ' || c == '\t' || c == '\r' || c == '\v' || c == '\f';
}
inline bool is_space(char c) {
    return is_blank(c) || c == '\n';
}

inline const char* skip_blanks(const char* p, const char* end) {
    while (p < end && is_blank(*p)) ++p;
    return p;
}
inline const char* skip_token(const char* p, const char* end) {
    while (p < end && !is_space(*p)) ++p;
    return p;
}

/// Parses a float at p (fast_float, correctly rounded; a leading '+' allowed); the number must end
/// at a blank, a newline or `end`. Returns the pointer past it, or nullptr when malformed.
inline const char* parse_float(const char* p, const char* end, float& out) {
    if (p < end && *p == '+') ++p;
    auto r = fast_float::from_chars(p, end, out);
    if (r.ec != std::errc() || r.ptr == p) return nullptr;
    if (r.ptr < end && !is_space(*r.ptr)) return nullptr;
    return r.ptr;
}

/// Same for a double (PLY double properties).
inline const char* parse_double(const char* p, const char* end, double& out) {
    if (p < end && *p == '+') ++p;
    auto r = fast_float::from_chars(p, end, out);
    if (r.ec != std::errc() || r.ptr == p) return nullptr;
    if (r.ptr < end && !is_space(*r.ptr)) return nullptr;
    return r.ptr;
}

/// Parses a decimal integer with optional sign; ends at a blank, newline, `end` or `stop` (e.g. '/').
inline const char* parse_int(const char* p, const char* end, int64_t& out, char stop = '\0') {
    bool neg = false;
    if (p < end && (*p == '-' || *p == '+')) {
        neg = *p == '-';
        ++p;
    }
    const char* start = p;
    uint64_t v = 0;
    while (p < end && static_cast<unsigned>(*p - '0') < 10u) {
        if (v > (uint64_t(1) << 58)) return nullptr;  // far beyond any index or count
        v = v * 10 + static_cast<unsigned>(*p - '0');
        ++p;
    }
    if (p == start) return nullptr;
    if (p < end && !is_space(*p) && !(stop != '\0' && *p == stop)) return nullptr;
    out = neg ? -static_cast<int64_t>(v) : static_cast<int64_t>(v);
    return p;
}

/// "line N" / "byte N" for error positions.
std::string line_pos(std::size_t line);
std::string byte_pos(std::size_t offset);
/// Quotes at most 40 characters of a token for an error message.
std::string quote(const char* b, const char* e);

// ---- output ----

/// Where encoded bytes go: a file descriptor, directly or through a gzip stream.
class Sink {
public:
    virtual ~Sink() = default;
    virtual void write(const char* data, std::size_t size) = 0;
    /// Flushes everything (gzip trailer); must be called once after the last write.
    virtual void finish() = 0;
};

/// A large output buffer in front of a Sink, with number formatting that round-trips exactly.
class OutBuffer {
public:
    explicit OutBuffer(Sink& sink, std::size_t capacity = std::size_t(1) << 20);
    ~OutBuffer();
    OutBuffer(const OutBuffer&) = delete;
    OutBuffer& operator=(const OutBuffer&) = delete;

    /// A pointer where at least n bytes (n <= capacity) can be written; finish with commit().
    char* reserve(std::size_t n) {
        if (size_ + n > capacity_) flush();
        return buf_ + size_;
    }
    void commit(char* until) { size_ = static_cast<std::size_t>(until - buf_); }
    void put(const char* s, std::size_t n);
    void put(const std::string& s) { put(s.data(), s.size()); }
    void put_char(char c) {
        char* p = reserve(1);
        *p = c;
        size_ += 1;
    }
    void flush();

private:
    Sink& sink_;
    char* buf_;
    std::size_t size_ = 0, capacity_;
};

/// Writes the shortest decimal that reads back as exactly `v` (std::to_chars); needs 24 bytes.
char* format_float(char* p, float v);
char* format_uint(char* p, uint64_t v);

void write_ply(OutBuffer& out, const Mesh& mesh, bool ascii, const FaceAttributes& faces);
void write_obj(OutBuffer& out, const Mesh& mesh);
void write_off(OutBuffer& out, const Mesh& mesh);
void write_stl(OutBuffer& out, const Mesh& mesh, bool ascii);

}  // namespace meshcvd::detail
