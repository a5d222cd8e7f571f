// PLY (Turk 1994; the format as documented by Bourke): ascii, binary little and big endian, any
// scalar and list types, extra properties and elements skipped. Polygons are fan-triangulated.

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <atomic>
#include <charconv>
#include <cmath>
#include <limits>
#include <string_view>

#include "io_detail.hpp"

namespace meshcvd::detail {

namespace {

enum class PType : uint8_t { i8, u8, i16, u16, i32, u32, f32, f64 };
constexpr std::size_t kTypeSize[] = {1, 1, 2, 2, 4, 4, 4, 8};
inline std::size_t type_size(PType t) {
    return kTypeSize[static_cast<int>(t)];
}
inline bool is_integer(PType t) {
    return t < PType::f32;
}

bool type_from_name(std::string_view s, PType& t) {
    struct Entry {
        const char* name;
        PType type;
    };
    static const Entry kNames[] = {
        {"char", PType::i8},   {"int8", PType::i8},     {"uchar", PType::u8},   {"uint8", PType::u8},
        {"short", PType::i16}, {"int16", PType::i16},   {"ushort", PType::u16}, {"uint16", PType::u16},
        {"int", PType::i32},   {"int32", PType::i32},   {"uint", PType::u32},   {"uint32", PType::u32},
        {"float", PType::f32}, {"float32", PType::f32}, {"double", PType::f64}, {"float64", PType::f64},
    };
    for (const Entry& e : kNames)
        if (s == e.name) {
            t = e.type;
            return true;
        }
    return false;
}

struct Prop {
    std::string name;
    PType type = PType::f32;  // list: item type
    bool list = false;
    PType count_type = PType::u8;
};

struct Element {
    std::string name;
    uint64_t count = 0;
    std::vector<Prop> props;
    std::size_t line = 0;
};

enum class Encoding { none, ascii, little, big };

struct Header {
    Encoding enc = Encoding::none;
    std::vector<Element> elements;
    std::size_t body = 0;       // byte offset of the first body byte
    std::size_t body_line = 0;  // line number of the first body line (ascii)
};

std::vector<std::string_view> split(const char* b, const char* e) {
    std::vector<std::string_view> out;
    for (;;) {
        while (b < e && is_space(*b)) ++b;
        if (b == e) return out;
        const char* t = b;
        while (b < e && !is_space(*b)) ++b;
        out.emplace_back(t, static_cast<std::size_t>(b - t));
    }
}

Header parse_header(const char* data, std::size_t size, const std::string& name) {
    Header h;
    const char* p = data;
    const char* end = data + size;
    std::size_t line = 0;
    bool ended = false;
    while (p < end) {
        const char* nl = static_cast<const char*>(std::memchr(p, '\n', static_cast<std::size_t>(end - p)));
        const char* le = nl ? nl : end;
        ++line;
        std::vector<std::string_view> tok = split(p, le);
        const char* next = nl ? nl + 1 : end;
        if (line == 1) {
            if (tok.size() != 1 || tok[0] != "ply")
                throw InputError(name, "not a PLY file (bad magic: the first line must be 'ply')",
                                 line_pos(1));
            p = next;
            continue;
        }
        if (tok.empty()) {
            p = next;
            continue;
        }
        std::string_view kw = tok[0];
        if (kw == "comment" || kw == "obj_info") {
        } else if (kw == "format") {
            if (tok.size() < 2) throw InputError(name, "format line without an encoding", line_pos(line));
            if (tok[1] == "ascii")
                h.enc = Encoding::ascii;
            else if (tok[1] == "binary_little_endian")
                h.enc = Encoding::little;
            else if (tok[1] == "binary_big_endian")
                h.enc = Encoding::big;
            else
                throw InputError(name, "unknown PLY encoding '" + std::string(tok[1]) + "'", line_pos(line));
        } else if (kw == "element") {
            int64_t count = 0;
            if (tok.size() != 3 || !parse_int(tok[2].data(), tok[2].data() + tok[2].size(), count) ||
                count < 0)
                throw InputError(name, "malformed element line (expected 'element NAME COUNT')",
                                 line_pos(line));
            Element el;
            el.name = std::string(tok[1]);
            el.count = static_cast<uint64_t>(count);
            el.line = line;
            h.elements.push_back(std::move(el));
        } else if (kw == "property") {
            if (h.elements.empty()) throw InputError(name, "property before any element", line_pos(line));
            Prop pr;
            if (tok.size() >= 2 && tok[1] == "list") {
                if (tok.size() != 5 || !type_from_name(tok[2], pr.count_type) ||
                    !type_from_name(tok[3], pr.type))
                    throw InputError(name,
                                     "malformed list property (expected 'property list TYPE TYPE NAME')",
                                     line_pos(line));
                if (!is_integer(pr.count_type))
                    throw InputError(name, "list count type must be an integer type", line_pos(line));
                pr.list = true;
                pr.name = std::string(tok[4]);
            } else {
                if (tok.size() != 3 || !type_from_name(tok[1], pr.type))
                    throw InputError(name,
                                     "malformed property (expected 'property TYPE NAME' with a PLY type)",
                                     line_pos(line));
                pr.name = std::string(tok[2]);
            }
            h.elements.back().props.push_back(std::move(pr));
        } else if (kw == "end_header") {
            h.body = static_cast<std::size_t>(next - data);
            h.body_line = line + 1;
            ended = true;
            break;
        } else {
            throw InputError(name, "unknown PLY header keyword " + quote(kw.data(), kw.data() + kw.size()),
                             line_pos(line));
        }
        p = next;
    }
    if (!ended) throw InputError(name, "the PLY header has no end_header line", line_pos(line));
    if (h.enc == Encoding::none) throw InputError(name, "the PLY header has no format line", line_pos(line));
    return h;
}

// ---- binary scalars ----

template <typename T>
inline T load(const char* p, bool swap) {
    T v;
    if (!swap) {
        std::memcpy(&v, p, sizeof(T));
    } else {
        char b[sizeof(T)];
        for (std::size_t i = 0; i < sizeof(T); ++i) b[i] = p[sizeof(T) - 1 - i];
        std::memcpy(&v, b, sizeof(T));
    }
    return v;
}

double load_double(const char* p, PType t, bool swap) {
    switch (t) {
        case PType::i8:
            return static_cast<int8_t>(*p);
        case PType::u8:
            return static_cast<uint8_t>(*p);
        case PType::i16:
            return load<int16_t>(p, swap);
        case PType::u16:
            return load<uint16_t>(p, swap);
        case PType::i32:
            return load<int32_t>(p, swap);
        case PType::u32:
            return load<uint32_t>(p, swap);
        case PType::f32:
            return load<float>(p, swap);
        case PType::f64:
            return load<double>(p, swap);
    }
    return 0;
}

/// Integer value of an integer-typed scalar; float types are ruled out by the header checks (-1 here).
/// A double holds every 8- to 32-bit integer exactly, so this goes through load_double.
int64_t load_int(const char* p, PType t, bool swap) {
    if (t == PType::f32 || t == PType::f64) return -1;
    return static_cast<int64_t>(load_double(p, t, swap));
}

/// Float value of a coordinate read as double (or float: the conversion is then exact).
bool to_float(double d, float& f) {
    if (!std::isfinite(d) || std::fabs(d) > static_cast<double>(std::numeric_limits<float>::max()))
        return false;
    f = static_cast<float>(d);
    return true;
}

struct Roles {
    int x = -1, y = -1, z = -1;  // vertex element: property indices
    int indices = -1;            // face element: the vertex_indices list
};

class PlyReader {
public:
    PlyReader(const char* data, std::size_t size, const std::string& name)
        : data_(data), size_(size), name_(name) {}

    Mesh run() {
        h_ = parse_header(data_, size_, name_);
        locate_elements();
        check_sizes();
        if (h_.enc == Encoding::ascii)
            read_ascii();
        else
            read_binary(h_.enc == Encoding::big ? host_little() : !host_little());
        if (mesh_.triangles.empty()) throw InputError(name_, "no triangles");
        return std::move(mesh_);
    }

private:
    static bool host_little() {
        const uint16_t one = 1;
        char c;
        std::memcpy(&c, &one, 1);
        return c == 1;
    }

    void locate_elements() {
        int strips = -1;
        for (std::size_t i = 0; i < h_.elements.size(); ++i) {
            const Element& el = h_.elements[i];
            if (el.name == "vertex" && vertex_ < 0) vertex_ = static_cast<int>(i);
            if (el.name == "face" && face_ < 0) face_ = static_cast<int>(i);
            if (el.name == "tristrips" && strips < 0) strips = static_cast<int>(i);
        }
        // Triangle strips (Stanford scans: one list, -1 restarts a strip) when there is no face element.
        if (face_ < 0 && strips >= 0) {
            face_ = strips;
            strips_ = true;
        }
        if (vertex_ < 0) throw InputError(name_, "the PLY header declares no vertex element", line_pos(1));
        const Element& v = h_.elements[std::size_t(vertex_)];
        for (std::size_t k = 0; k < v.props.size(); ++k) {
            const Prop& pr = v.props[k];
            int* slot = pr.name == "x" ? &vr_.x : pr.name == "y" ? &vr_.y : pr.name == "z" ? &vr_.z : nullptr;
            if (slot && !pr.list && *slot < 0) *slot = static_cast<int>(k);
        }
        if (vr_.x < 0 || vr_.y < 0 || vr_.z < 0)
            throw InputError(name_, "the vertex element lacks scalar x, y and z properties",
                             line_pos(v.line));
        if (v.count >= kInvalid)
            throw InputError(name_, "too many vertices for 32-bit indices", line_pos(v.line));
        nv_ = v.count;
        if (face_ < 0)
            throw InputError(name_, "no triangles (the PLY header declares no face or tristrips element)");
        const Element& f = h_.elements[std::size_t(face_)];
        for (std::size_t k = 0; k < f.props.size(); ++k) {
            const Prop& pr = f.props[k];
            if (pr.list && (pr.name == "vertex_indices" || pr.name == "vertex_index")) {
                fr_.indices = static_cast<int>(k);
                break;
            }
        }
        if (fr_.indices < 0)
            throw InputError(name_, "the " + f.name + " element has no vertex_indices list",
                             line_pos(f.line));
        if (!is_integer(f.props[std::size_t(fr_.indices)].type))
            throw InputError(name_, "vertex_indices must have an integer item type", line_pos(f.line));
    }

    /// A header must not promise more than the body can hold: this bound is checked before any
    /// allocation sized from the header.
    void check_sizes() {
        const bool ascii = h_.enc == Encoding::ascii;
        const unsigned __int128 body = size_ - h_.body;
        unsigned __int128 need = 0;
        for (const Element& el : h_.elements) {
            std::size_t per = 0;
            for (const Prop& pr : el.props)
                per += ascii ? 2 : pr.list ? type_size(pr.count_type) : type_size(pr.type);
            need += static_cast<unsigned __int128>(el.count) * per;
        }
        if (ascii && need > 0) need -= 1;  // the last token needs no separator
        if (need > body) {
            throw InputError(name_,
                             "the header declares more data than the file holds (at least " +
                                 std::to_string(static_cast<unsigned long long>(std::min<unsigned __int128>(
                                     need, std::numeric_limits<unsigned long long>::max()))) +
                                 " bytes needed, " + std::to_string(size_ - h_.body) + " present)",
                             byte_pos(h_.body));
        }
        // One float of spare room: a 16-byte load at the last vertex stays inside the allocation, so the
        // closest-point index (Embree) can read the positions in place (closest_point.hpp, Borrow).
        reserve_huge(mesh_.positions, 3 * nv_ + 1);
        mesh_.positions.resize(3 * nv_);
        // Triangles are counted as the body parses; reserving assumes triangles, within the body size.
        const Element& f = h_.elements[std::size_t(face_)];
        std::size_t per_face = ascii ? 8
                                     : type_size(f.props[std::size_t(fr_.indices)].count_type) +
                                           3 * type_size(f.props[std::size_t(fr_.indices)].type);
        if (strips_)  // a strip of L indices holds at most L - 2 triangles
            reserve_huge(
                mesh_.triangles,
                3 * ((size_ - h_.body) / (ascii ? 2 : type_size(f.props[std::size_t(fr_.indices)].type))));
        else
            reserve_huge(mesh_.triangles, 3 * std::min<uint64_t>(f.count, (size_ - h_.body) / per_face + 1));
    }

    [[noreturn]] void fail(const std::string& msg, const char* at) const {
        throw InputError(name_, msg, byte_pos(static_cast<std::size_t>(at - data_)));
    }

    [[noreturn]] void truncated(const Element& el, uint64_t i, const char* at) const {
        fail("truncated body: " + el.name + " " + std::to_string(i) + " of " + std::to_string(el.count) +
                 " is incomplete",
             at);
    }

    /// A strip a b c d e... gives (a b c) (c b d) (c d e)...: every other triangle is flipped to keep
    /// one orientation; kInvalid (-1 in the file) restarts, and triangles repeating a vertex (used by
    /// strip encoders to turn corners) are dropped.
    void add_strip(const uint32_t* idx, std::size_t n) {
        std::size_t run = 0;
        for (std::size_t k = 0; k < n; ++k) {
            if (idx[k] == kInvalid) {
                run = 0;
                continue;
            }
            if (++run < 3) continue;
            uint32_t a = idx[k - 2], b = idx[k - 1], c = idx[k];
            if (run % 2 == 0) std::swap(a, b);
            if (a == b || b == c || a == c) continue;
            mesh_.triangles.push_back(a);
            mesh_.triangles.push_back(b);
            mesh_.triangles.push_back(c);
        }
    }

    void add_face(const uint32_t* idx, std::size_t n) {
        for (std::size_t k = 1; k + 1 < n; ++k) {
            mesh_.triangles.push_back(idx[0]);
            mesh_.triangles.push_back(idx[k]);
            mesh_.triangles.push_back(idx[k + 1]);
        }
    }

    std::string bad_index(int64_t v) const {
        return "vertex index " + std::to_string(v) + " out of range (the file has " + std::to_string(nv_) +
               " vertices)";
    }

    // ---- binary ----

    void read_binary(bool swap) {
        const char* p = data_ + h_.body;
        for (std::size_t e = 0; e < h_.elements.size(); ++e) {
            const Element& el = h_.elements[e];
            if (static_cast<int>(e) == vertex_)
                p = binary_vertices(el, p, swap);
            else if (static_cast<int>(e) == face_)
                p = binary_faces(el, p, swap);
            else
                p = binary_skip(el, p, swap);
        }
    }

    static bool fixed_size(const Element& el, std::size_t& stride) {
        stride = 0;
        for (const Prop& pr : el.props) {
            if (pr.list) return false;
            stride += type_size(pr.type);
        }
        return true;
    }

    /// Skips one list/scalar property, returning the new position (bounds-checked).
    const char* skip_prop(const Element& el, uint64_t i, const Prop& pr, const char* p, bool swap) {
        const char* end = data_ + size_;
        if (!pr.list) {
            if (static_cast<std::size_t>(end - p) < type_size(pr.type)) truncated(el, i, p);
            return p + type_size(pr.type);
        }
        std::size_t cs = type_size(pr.count_type);
        if (static_cast<std::size_t>(end - p) < cs) truncated(el, i, p);
        int64_t n = load_int(p, pr.count_type, swap);
        if (n < 0) fail("negative list length in " + el.name + " " + std::to_string(i), p);
        p += cs;
        if (static_cast<uint64_t>(n) > static_cast<std::size_t>(end - p) / type_size(pr.type))
            truncated(el, i, p);
        return p + static_cast<std::size_t>(n) * type_size(pr.type);
    }

    const char* binary_skip(const Element& el, const char* p, bool swap) {
        std::size_t stride;
        if (fixed_size(el, stride)) {
            if (stride == 0) return p;
            std::size_t room = static_cast<std::size_t>(data_ + size_ - p) / stride;
            if (el.count > room) truncated(el, room, p + room * stride);
            return p + static_cast<std::size_t>(el.count) * stride;
        }
        for (uint64_t i = 0; i < el.count; ++i)
            for (const Prop& pr : el.props) p = skip_prop(el, i, pr, p, swap);
        return p;
    }

    const char* binary_vertices(const Element& el, const char* p, bool swap) {
        const char* end = data_ + size_;
        float* out = mesh_.positions.data();
        std::size_t stride;
        if (fixed_size(el, stride)) {
            if (el.count > static_cast<std::size_t>(end - p) / stride)
                truncated(el, static_cast<std::size_t>(end - p) / stride, end);
            std::size_t off[3] = {0, 0, 0};
            const int role[3] = {vr_.x, vr_.y, vr_.z};
            for (int c = 0; c < 3; ++c)
                for (int k = 0; k < role[c]; ++k) off[c] += type_size(el.props[std::size_t(k)].type);
            PType t[3] = {el.props[std::size_t(vr_.x)].type, el.props[std::size_t(vr_.y)].type,
                          el.props[std::size_t(vr_.z)].type};
            if (!swap && t[0] == PType::f32 && t[1] == PType::f32 && t[2] == PType::f32) {
                // The common layout: a tight copy, then one finiteness scan. Large arrays are copied
                // and scanned in parallel blocks (a reduction the compiler vectorizes: the smallest
                // exponent field of the complemented bits is 0 exactly where a coordinate is inf or NaN);
                // the serial scan below then only runs to find the first culprit for the message.
                if (stride == 12 && off[0] == 0 && off[1] == 4 && off[2] == 8) {
                    const std::size_t n = 3 * nv_;
                    constexpr std::size_t kBlock = 3 << 14;
                    if (n >= 4 * kBlock) {
                        std::atomic<bool> finite{true};
                        using Range = tbb::blocked_range<std::size_t>;
                        tbb::parallel_for(Range(0, (n + kBlock - 1) / kBlock, 1), [&](const Range& r) {
                            for (std::size_t b = r.begin(); b < r.end(); ++b) {
                                const std::size_t i0 = b * kBlock, i1 = std::min(n, i0 + kBlock);
                                std::memcpy(out + i0, p + 4 * i0, 4 * (i1 - i0));
                                uint32_t low = 0x7f800000u;
                                for (std::size_t i = i0; i < i1; ++i) {
                                    uint32_t u;
                                    std::memcpy(&u, out + i, sizeof u);
                                    low = std::min(low, ~u & 0x7f800000u);
                                }
                                if (low == 0) finite = false;
                            }
                        });
                        if (finite) return p + nv_ * stride;
                    } else if (nv_ > 0) {
                        std::memcpy(out, p, 12 * nv_);
                    }
                } else {
                    for (std::size_t i = 0; i < nv_; ++i) {
                        const char* q = p + i * stride;
                        std::memcpy(out + 3 * i, q + off[0], 4);
                        std::memcpy(out + 3 * i + 1, q + off[1], 4);
                        std::memcpy(out + 3 * i + 2, q + off[2], 4);
                    }
                }
                for (std::size_t i = 0; i < 3 * nv_; ++i)
                    if (!std::isfinite(out[i]))
                        fail("non-finite coordinate (NaN or infinity)", p + (i / 3) * stride);
            } else {
                for (std::size_t i = 0; i < nv_; ++i) {
                    const char* q = p + i * stride;
                    for (int c = 0; c < 3; ++c)
                        if (!to_float(load_double(q + off[c], t[c], swap), out[3 * i + std::size_t(c)]))
                            fail("non-finite or out-of-range coordinate", q);
                }
            }
            return p + nv_ * stride;
        }
        for (uint64_t i = 0; i < el.count; ++i) {
            const char* start = p;
            for (std::size_t k = 0; k < el.props.size(); ++k) {
                const Prop& pr = el.props[k];
                int c = static_cast<int>(k) == vr_.x   ? 0
                        : static_cast<int>(k) == vr_.y ? 1
                        : static_cast<int>(k) == vr_.z ? 2
                                                       : -1;
                if (c >= 0) {
                    if (static_cast<std::size_t>(end - p) < type_size(pr.type)) truncated(el, i, p);
                    if (!to_float(load_double(p, pr.type, swap), out[3 * i + std::size_t(c)]))
                        fail("non-finite or out-of-range coordinate", start);
                }
                p = skip_prop(el, i, pr, p, swap);
            }
        }
        return p;
    }

    const char* binary_faces(const Element& el, const char* p, bool swap) {
        const char* end = data_ + size_;
        const Prop& ip = el.props[std::size_t(fr_.indices)];
        if (!strips_ && !swap && el.props.size() == 1 && ip.count_type == PType::u8 &&
            (ip.type == PType::i32 || ip.type == PType::u32)) {
            // The common layout (uchar count, int indices, nothing else): a tight loop.
            const bool is_signed = ip.type == PType::i32;
            // All triangles (13-byte records) with valid indices, the usual file: checked and copied in
            // one parallel pass (the same array); anything else is undone and takes the loop below,
            // which finds the culprit (or reads the polygons).
            const std::size_t nfc = static_cast<std::size_t>(el.count);
            if (nfc >= 65536 && nv_ <= 0xffffffffull && static_cast<std::size_t>(end - p) / 13 >= nfc) {
                std::atomic<bool> ok{true};
                using Range = tbb::blocked_range<std::size_t>;
                const uint32_t nv = static_cast<uint32_t>(nv_);
                const std::size_t base = mesh_.triangles.size();
                mesh_.triangles.resize(base + 3 * nfc);
                uint32_t* out = mesh_.triangles.data() + base;
                tbb::parallel_for(Range(0, nfc, 32768), [&](const Range& r) {
                    bool good = true;
                    for (std::size_t i = r.begin(); i < r.end(); ++i) {
                        const char* q = p + 13 * i;
                        uint32_t idx[3];
                        std::memcpy(idx, q + 1, 12);
                        good &= static_cast<uint8_t>(q[0]) == 3 && idx[0] < nv && idx[1] < nv && idx[2] < nv;
                        std::memcpy(out + 3 * i, idx, 12);
                    }
                    if (!good) ok = false;
                });
                if (ok) return p + 13 * nfc;
                mesh_.triangles.resize(base);
            }
            for (uint64_t i = 0; i < el.count; ++i) {
                if (p == end) truncated(el, i, p);
                std::size_t n = static_cast<uint8_t>(*p);
                if (static_cast<std::size_t>(end - p - 1) < 4 * n) truncated(el, i, p);
                if (n < 3) fail("face " + std::to_string(i) + " has fewer than three corners", p);
                uint32_t idx[256];
                std::memcpy(idx, p + 1, 4 * n);
                for (std::size_t k = 0; k < n; ++k)
                    if (idx[k] >= nv_)
                        fail(bad_index(is_signed ? int64_t(int32_t(idx[k])) : int64_t(idx[k])), p);
                if (n == 3) {
                    mesh_.triangles.insert(mesh_.triangles.end(), idx, idx + 3);
                } else {
                    add_face(idx, n);
                }
                p += 1 + 4 * n;
            }
            return p;
        }
        std::vector<uint32_t> idx;
        for (uint64_t i = 0; i < el.count; ++i) {
            const char* start = p;
            for (std::size_t k = 0; k < el.props.size(); ++k) {
                const Prop& pr = el.props[k];
                if (static_cast<int>(k) != fr_.indices) {
                    p = skip_prop(el, i, pr, p, swap);
                    continue;
                }
                std::size_t cs = type_size(pr.count_type), is = type_size(pr.type);
                if (static_cast<std::size_t>(end - p) < cs) truncated(el, i, p);
                int64_t n = load_int(p, pr.count_type, swap);
                p += cs;
                if (n < 0 || (n < 3 && !strips_))
                    fail("face " + std::to_string(i) + " has fewer than three corners", start);
                if (static_cast<uint64_t>(n) > static_cast<std::size_t>(end - p) / is)
                    truncated(el, i, start);
                idx.resize(static_cast<std::size_t>(n));
                for (std::size_t c = 0; c < idx.size(); ++c, p += is) {
                    int64_t v = load_int(p, pr.type, swap);
                    if (strips_ && v == -1) {
                        idx[c] = kInvalid;
                        continue;
                    }
                    if (v < 0 || static_cast<uint64_t>(v) >= nv_) fail(bad_index(v), start);
                    idx[c] = static_cast<uint32_t>(v);
                }
                if (strips_)
                    add_strip(idx.data(), idx.size());
                else
                    add_face(idx.data(), idx.size());
            }
        }
        return p;
    }

    // ---- ascii ----

    struct Tokens {
        const char* p;
        const char* end;
        std::size_t line;
        bool next(const char*& b, const char*& e) {
            while (p < end && is_space(*p)) {
                if (*p == '\n') ++line;
                ++p;
            }
            if (p == end) return false;
            b = p;
            p = skip_token(p, end);
            e = p;
            return true;
        }
    };

    [[noreturn]] void fail_line(const std::string& msg, std::size_t line) const {
        throw InputError(name_, msg, line_pos(line));
    }

    void token(Tokens& t, const Element& el, uint64_t i, const char*& b, const char*& e) {
        if (!t.next(b, e))
            fail_line("unexpected end of file in " + el.name + " " + std::to_string(i) + " of " +
                          std::to_string(el.count),
                      t.line);
    }

    int64_t ascii_int(Tokens& t, const Element& el, uint64_t i) {
        const char *b, *e;
        token(t, el, i, b, e);
        int64_t v;
        if (!parse_int(b, e, v)) fail_line("malformed integer " + quote(b, e) + " in " + el.name, t.line);
        return v;
    }

    void read_ascii() {
        Tokens t{data_ + h_.body, data_ + size_, h_.body_line};
        std::vector<uint32_t> idx;
        for (std::size_t e = 0; e < h_.elements.size(); ++e) {
            const Element& el = h_.elements[e];
            const bool is_vertex = static_cast<int>(e) == vertex_, is_face = static_cast<int>(e) == face_;
            if (el.props.empty()) continue;  // nothing to read, however large the count
            for (uint64_t i = 0; i < el.count; ++i) {
                std::size_t first_line = t.line;
                for (std::size_t k = 0; k < el.props.size(); ++k) {
                    const Prop& pr = el.props[k];
                    const int ki = static_cast<int>(k);
                    const char *b, *en;
                    if (pr.list) {
                        int64_t n = ascii_int(t, el, i);
                        if (n < 0) fail_line("negative list length in " + el.name, t.line);
                        if (is_face && ki == fr_.indices) {
                            if (n < 3 && !strips_)
                                fail_line("face " + std::to_string(i) + " has fewer than three corners",
                                          t.line);
                            if (static_cast<uint64_t>(n) > (size_ - h_.body))
                                fail_line("list length larger than the file", t.line);
                            idx.resize(static_cast<std::size_t>(n));
                            for (auto& v : idx) {
                                int64_t x = ascii_int(t, el, i);
                                if (strips_ && x == -1) {
                                    v = kInvalid;
                                    continue;
                                }
                                if (x < 0 || static_cast<uint64_t>(x) >= nv_) fail_line(bad_index(x), t.line);
                                v = static_cast<uint32_t>(x);
                            }
                            if (strips_)
                                add_strip(idx.data(), idx.size());
                            else
                                add_face(idx.data(), idx.size());
                        } else {
                            for (int64_t c = 0; c < n; ++c) token(t, el, i, b, en);
                        }
                        continue;
                    }
                    token(t, el, i, b, en);
                    int c = !is_vertex ? -1 : ki == vr_.x ? 0 : ki == vr_.y ? 1 : ki == vr_.z ? 2 : -1;
                    if (c < 0) continue;
                    float& out = mesh_.positions[3 * i + std::size_t(c)];
                    bool ok;
                    if (pr.type == PType::f32) {
                        ok = parse_float(b, en, out) != nullptr;
                    } else if (pr.type == PType::f64) {
                        double d;
                        ok = parse_double(b, en, d) != nullptr;
                        if (ok && !to_float(d, out))
                            fail_line("non-finite or out-of-range coordinate", first_line);
                    } else {
                        int64_t v = 0;
                        ok = parse_int(b, en, v) != nullptr;
                        out = static_cast<float>(v);
                    }
                    if (!ok)
                        fail_line("malformed number " + quote(b, en) + " for property " + pr.name, t.line);
                    if (!std::isfinite(out)) fail_line("non-finite coordinate (NaN or infinity)", t.line);
                }
            }
        }
    }

    const char* data_;
    std::size_t size_;
    const std::string& name_;
    Header h_;
    int vertex_ = -1, face_ = -1;
    bool strips_ = false;
    Roles vr_, fr_;
    std::size_t nv_ = 0;
    Mesh mesh_;
};

// ---- writing ----

inline char* store_le32(char* p, uint32_t v) {
    unsigned char b[4] = {static_cast<unsigned char>(v), static_cast<unsigned char>(v >> 8),
                          static_cast<unsigned char>(v >> 16), static_cast<unsigned char>(v >> 24)};
    std::memcpy(p, b, 4);
    return p + 4;
}

inline char* store_le_float(char* p, float f) {
    uint32_t u;
    std::memcpy(&u, &f, 4);
    return store_le32(p, u);
}

}  // namespace

Mesh parse_ply(const char* data, std::size_t size, const std::string& name) {
    return PlyReader(data, size, name).run();
}

void write_ply(OutBuffer& out, const Mesh& mesh, bool ascii, const FaceAttributes& faces) {
    const std::size_t nv = mesh.num_vertices(), nt = mesh.num_triangles();
    const bool cl = !faces.cluster.empty(), rgb = !faces.rgb.empty();
    std::string h = "ply\nformat ";
    h += ascii ? "ascii 1.0\n" : "binary_little_endian 1.0\n";
    h += "comment written by meshcvd\n";
    h += "element vertex " + std::to_string(nv) + "\nproperty float x\nproperty float y\nproperty float z\n";
    h += "element face " + std::to_string(nt) + "\n";
    h += nv > 0x7fffffffu ? "property list uchar uint vertex_indices\n"
                          : "property list uchar int vertex_indices\n";
    if (cl) h += "property int cluster\n";
    if (rgb) h += "property uchar red\nproperty uchar green\nproperty uchar blue\n";
    h += "end_header\n";
    out.put(h);
    const float* pos = mesh.positions.data();
    const uint32_t* tri = mesh.triangles.data();
    if (ascii) {
        for (std::size_t i = 0; i < nv; ++i) {
            char* p = out.reserve(80);
            p = format_float(p, pos[3 * i]);
            *p++ = ' ';
            p = format_float(p, pos[3 * i + 1]);
            *p++ = ' ';
            p = format_float(p, pos[3 * i + 2]);
            *p++ = '\n';
            out.commit(p);
        }
        for (std::size_t t = 0; t < nt; ++t) {
            char* p = out.reserve(128);
            *p++ = '3';
            for (int c = 0; c < 3; ++c) {
                *p++ = ' ';
                p = format_uint(p, tri[3 * t + std::size_t(c)]);
            }
            if (cl) {
                *p++ = ' ';
                p = std::to_chars(p, p + 16, faces.cluster[t]).ptr;
            }
            if (rgb)
                for (int c = 0; c < 3; ++c) {
                    *p++ = ' ';
                    p = format_uint(p, faces.rgb[3 * t + std::size_t(c)]);
                }
            *p++ = '\n';
            out.commit(p);
        }
        return;
    }
    for (std::size_t i = 0; i < nv; ++i) {
        char* p = out.reserve(12);
        p = store_le_float(p, pos[3 * i]);
        p = store_le_float(p, pos[3 * i + 1]);
        p = store_le_float(p, pos[3 * i + 2]);
        out.commit(p);
    }
    for (std::size_t t = 0; t < nt; ++t) {
        char* p = out.reserve(20);
        *p++ = 3;
        p = store_le32(p, tri[3 * t]);
        p = store_le32(p, tri[3 * t + 1]);
        p = store_le32(p, tri[3 * t + 2]);
        if (cl) p = store_le32(p, static_cast<uint32_t>(faces.cluster[t]));
        if (rgb) {
            std::memcpy(p, &faces.rgb[3 * t], 3);
            p += 3;
        }
        out.commit(p);
    }
}

}  // namespace meshcvd::detail
