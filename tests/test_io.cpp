// Mesh I/O: exact round trips through every format and compression, hand-built files with unusual
// layouts, and every kind of malformed input (each must throw InputError naming file and place).

#include <dirent.h>
#include <gtest/gtest.h>
#include <sys/stat.h>
#include <unistd.h>
#include <zlib.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <functional>
#include <limits>
#include <sstream>
#include <string>
#include <vector>

#include "io_detail.hpp"
#include "meshcvd/generate.hpp"
#include "meshcvd/io.hpp"

using namespace meshcvd;

namespace {

#if defined(__SANITIZE_ADDRESS__)
constexpr bool kSanitized = true;
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
constexpr bool kSanitized = true;
#else
constexpr bool kSanitized = false;
#endif
#else
constexpr bool kSanitized = false;
#endif

class IoTest : public ::testing::Test {
protected:
    void SetUp() override {
        std::string tmpl = ::testing::TempDir() + "meshcvd_io_XXXXXX";
        std::vector<char> buf(tmpl.begin(), tmpl.end());
        buf.push_back('\0');
        ASSERT_NE(::mkdtemp(buf.data()), nullptr);
        dir_ = buf.data();
    }
    void TearDown() override {
        for (const std::string& f : list_dir()) std::remove((dir_ + "/" + f).c_str());
        ::rmdir(dir_.c_str());
    }
    std::string path(const std::string& name) const { return dir_ + "/" + name; }
    std::vector<std::string> list_dir() const {
        std::vector<std::string> out;
        if (DIR* d = ::opendir(dir_.c_str())) {
            while (dirent* e = ::readdir(d))
                if (std::strcmp(e->d_name, ".") != 0 && std::strcmp(e->d_name, "..") != 0)
                    out.push_back(e->d_name);
            ::closedir(d);
        }
        return out;
    }
    std::string write_file(const std::string& name, const std::string& bytes) const {
        std::string p = path(name);
        std::ofstream f(p, std::ios::binary);
        f.write(bytes.data(), std::streamsize(bytes.size()));
        return p;
    }
    static std::string read_file(const std::string& p) {
        std::ifstream f(p, std::ios::binary);
        std::stringstream ss;
        ss << f.rdbuf();
        return ss.str();
    }
    std::string dir_;
};

void expect_same(const Mesh& a, const Mesh& b, const std::string& what) {
    ASSERT_EQ(a.positions.size(), b.positions.size()) << what;
    ASSERT_EQ(a.triangles.size(), b.triangles.size()) << what;
    EXPECT_EQ(0, std::memcmp(a.positions.data(), b.positions.data(), a.positions.size() * sizeof(float)))
        << what << ": positions differ";
    EXPECT_TRUE(a.triangles == b.triangles) << what << ": triangles differ";
}

/// What reading the mesh back from STL gives: the welded soup.
Mesh welded(const Mesh& m) {
    std::vector<float> soup = detail::to_soup(m);
    return detail::weld_soup(soup.data(), m.num_triangles());
}

/// Runs f, expects an InputError whose text names `file` and contains `needle` (and `where`).
void expect_input_error(const std::function<void()>& f, const std::string& needle, const std::string& file,
                        const std::string& where = {}) {
    try {
        f();
        ADD_FAILURE() << "no InputError; expected one containing '" << needle << "'";
    } catch (const InputError& e) {
        std::string what = e.what();
        EXPECT_NE(what.find(needle), std::string::npos) << "message: " << what;
        EXPECT_EQ(e.file(), file) << "message: " << what;
        if (!where.empty()) {
            EXPECT_NE(e.position().find(where), std::string::npos) << "message: " << what;
        }
    } catch (const std::exception& e) {
        ADD_FAILURE() << "wrong exception type: " << e.what();
    }
}

Mesh parse(const std::string& bytes, Format f, const std::string& name = "mem") {
    return parse_mesh(bytes.data(), bytes.size(), f, name);
}

void expect_parse_error(const std::string& bytes, Format f, const std::string& needle,
                        const std::string& where = {}) {
    expect_input_error([&] { parse(bytes, f, "bad.file"); }, needle, "bad.file", where);
}

/// Builds binary bodies in either byte order.
struct Bytes {
    std::string s;
    bool big = false;
    template <typename T>
    Bytes& put(T v) {
        char b[sizeof(T)];
        std::memcpy(b, &v, sizeof(T));
        if (big) std::reverse(b, b + sizeof(T));
        s.append(b, sizeof(T));
        return *this;
    }
};

std::string gzip(const std::string& data) {
    z_stream zs{};
    deflateInit2(&zs, 6, Z_DEFLATED, 15 + 16, 8, Z_DEFAULT_STRATEGY);
    std::string out(deflateBound(&zs, uLong(data.size())) + 64, '\0');
    zs.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(data.data()));
    zs.avail_in = uInt(data.size());
    zs.next_out = reinterpret_cast<Bytef*>(&out[0]);
    zs.avail_out = uInt(out.size());
    EXPECT_EQ(deflate(&zs, Z_FINISH), Z_STREAM_END);
    out.resize(zs.total_out);
    deflateEnd(&zs);
    return out;
}

const char* kSmallPly =
    "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n"
    "element face 2\nproperty list uchar int vertex_indices\nend_header\n"
    "0 0 0\n1 0 0\n1 1 0\n0 1 0\n3 0 1 2\n3 0 2 3\n";

Mesh small_quad() {
    Mesh m;
    m.positions = {0, 0, 0, 1, 0, 0, 1, 1, 0, 0, 1, 0};
    m.triangles = {0, 1, 2, 0, 2, 3};
    return m;
}

}  // namespace

// ---------------------------------------------------------------- round trips

TEST_F(IoTest, RoundTripEveryFormatIsExact) {
    std::vector<std::pair<std::string, Mesh>> meshes = {
        {"torus", make_torus(3000, 0.35, 0.7, 3)},
        {"square", make_random_square(400, 11, 0.5)},
        {"grid", make_grid(7, 5, 3.0, 1e-7)},
    };
    // values that stress shortest formatting: tiny, huge, negative zero, denormal
    Mesh odd = small_quad();
    odd.positions = {-0.0f,  1e-38f, 3.4e38f,   1.17549435e-38f, -1.0f / 3.0f, 16777217.0f,
                     1e-45f, 0.1f,   -7.5e-12f, 123456.789f,     -0.0f,        2.0f};
    meshes.push_back({"odd", odd});
    struct Target {
        std::string ext;
        bool ascii;
    };
    const std::vector<Target> targets = {{".ply", false}, {".ply", true}, {".obj", false}, {".off", false},
                                         {".stl", false}, {".stl", true}, {".PLY", false}, {".Obj", false}};
    for (const auto& [name, mesh] : meshes) {
        for (const Target& t : targets) {
            for (const char* gz : {"", ".gz"}) {
                std::string p = path(name + (t.ascii ? "_ascii" : "") + t.ext + gz);
                WriteOptions opt;
                opt.ascii = t.ascii;
                write_mesh(p, mesh, opt);
                Mesh back = read_mesh(p);
                bool stl = t.ext == ".stl";
                expect_same(stl ? welded(mesh) : mesh, back, p);
                if (*gz) {
                    std::string bytes = read_file(p);
                    ASSERT_TRUE(detail::has_gzip_magic(bytes.data(), bytes.size())) << p;
                }
            }
        }
    }
    // nothing but the written files: no temporaries left
    for (const std::string& f : list_dir()) EXPECT_NE(f[0], '.') << f;
}

TEST_F(IoTest, StlRoundTripOfWeldedMeshIsIdentity) {
    // A mesh without duplicate positions, vertices in first-appearance order, comes back unchanged.
    Mesh m = welded(make_torus(2000));
    for (const char* name : {"a.stl", "b.stl.gz"}) {
        write_mesh(path(name), m);
        expect_same(m, read_mesh(path(name)), name);
    }
}

TEST_F(IoTest, BinaryFormatsHaveExpectedLayout) {
    Mesh m = small_quad();
    write_mesh(path("q.ply"), m);
    std::string ply = read_file(path("q.ply"));
    std::size_t body = ply.find("end_header\n");
    ASSERT_NE(body, std::string::npos);
    EXPECT_EQ(ply.size(), body + 11 + 4 * 12 + 2 * 13);
    EXPECT_NE(ply.find("format binary_little_endian 1.0"), std::string::npos);
    write_mesh(path("q.stl"), m);
    std::string stl = read_file(path("q.stl"));
    EXPECT_EQ(stl.size(), 84u + 2 * 50);
    EXPECT_NE(stl.compare(0, 5, "solid"), 0);
    WriteOptions ascii;
    ascii.ascii = true;
    write_mesh(path("q_ascii.stl"), m, ascii);
    EXPECT_EQ(read_file(path("q_ascii.stl")).compare(0, 5, "solid"), 0);
    write_mesh(path("q_ascii.ply"), m, ascii);
    EXPECT_NE(read_file(path("q_ascii.ply")).find("format ascii 1.0"), std::string::npos);
}

TEST_F(IoTest, FaceAttributesGoIntoPlyOnly) {
    Mesh m = small_quad();
    FaceAttributes fa;
    fa.cluster = {7, -1};
    fa.rgb = {255, 0, 10, 1, 2, 3};
    WriteOptions ascii;
    ascii.ascii = true;
    write_mesh(path("c.ply"), m, ascii, fa);
    std::string text = read_file(path("c.ply"));
    EXPECT_NE(
        text.find("property int cluster\nproperty uchar red\nproperty uchar green\nproperty uchar blue\n"),
        std::string::npos);
    EXPECT_NE(text.find("3 0 1 2 7 255 0 10\n3 0 2 3 -1 1 2 3\n"), std::string::npos) << text;
    expect_same(m, read_mesh(path("c.ply")), "ascii with attributes");
    write_mesh(path("c_bin.ply"), m, {}, fa);
    std::string bin = read_file(path("c_bin.ply"));
    std::size_t body = bin.find("end_header\n") + 11;
    ASSERT_EQ(bin.size(), body + 4 * 12 + 2 * (13 + 4 + 3));
    int32_t c1;
    std::memcpy(&c1, bin.data() + body + 48 + 20 + 13, 4);
    EXPECT_EQ(c1, -1);
    EXPECT_EQ(static_cast<unsigned char>(bin[body + 48 + 20 + 17]), 1);
    expect_same(m, read_mesh(path("c_bin.ply")), "binary with attributes");
    // other formats accept and ignore them
    write_mesh(path("c.obj"), m, {}, fa);
    expect_same(m, read_mesh(path("c.obj")), "obj");
    // mismatched sizes are refused before anything is created
    fa.cluster.push_back(3);
    EXPECT_THROW(write_mesh(path("d.ply"), m, {}, fa), OutputError);
    EXPECT_FALSE(std::ifstream(path("d.ply")).good());
}

TEST_F(IoTest, OverwriteReplacesFileAndKeepsNoTemporaries) {
    write_mesh(path("m.obj"), make_torus(500));
    write_mesh(path("m.obj"), small_quad());
    expect_same(small_quad(), read_mesh(path("m.obj")), "overwritten");
    EXPECT_EQ(list_dir().size(), 1u);
}

TEST(Io, FormatFromPath) {
    EXPECT_EQ(format_from_path("a/b.ply"), Format::ply);
    EXPECT_EQ(format_from_path("B.PLY.GZ"), Format::ply);
    EXPECT_EQ(format_from_path("x.Obj"), Format::obj);
    EXPECT_EQ(format_from_path("x.off.gz"), Format::off);
    EXPECT_EQ(format_from_path("dir.stl/x.STL"), Format::stl);
    EXPECT_THROW(format_from_path("x.xyz"), InputError);
    EXPECT_THROW(format_from_path("x.gz"), InputError);
    EXPECT_THROW(format_from_path("noext"), InputError);
    EXPECT_THROW(format_from_path("x.ply/"), InputError);
}

// ---------------------------------------------------------------- unusual but valid inputs

TEST_F(IoTest, PlyAnyTypesBothEndiansAndExtraElements) {
    // Vertex: double x, uchar flag, float y, list of short (junk), int16 z. An "edge" element before the
    // faces; faces with a ushort count, int16 "vertex_index", and a trailing float property.
    const double xs[5] = {0.5, -1.25, 3.0, 1e-3, 2.0};
    const float ys[5] = {0.1f, 0.2f, -0.3f, 4.0f, 5.5f};
    const int16_t zs[5] = {-3, 0, 7, 32000, 1};
    const std::vector<std::vector<int16_t>> faces = {{0, 1, 2}, {1, 2, 3, 4}, {4, 3, 0}};
    Mesh expect;
    for (int i = 0; i < 5; ++i)
        expect.positions.insert(expect.positions.end(), {float(xs[i]), ys[i], float(zs[i])});
    expect.triangles = {0, 1, 2, 1, 2, 3, 1, 3, 4, 4, 3, 0};
    const char* header_fmt =
        "ply\nformat %s 1.0\ncomment odd types\nobj_info test\nelement vertex 5\nproperty float64 x\n"
        "property uchar flag\nproperty float32 y\nproperty list uint8 short junk\nproperty int16 z\n"
        "element edge 2\nproperty int vertex1\nproperty uint vertex2\nproperty list uchar double w\n"
        "element face 3\nproperty list ushort int16 vertex_index\nproperty float quality\n"
        "element empty 1000000000000\nend_header\n";
    for (bool big : {false, true}) {
        Bytes b;
        b.big = big;
        char header[1024];
        std::snprintf(header, sizeof header, header_fmt, big ? "binary_big_endian" : "binary_little_endian");
        b.s = header;
        for (int i = 0; i < 5; ++i) {
            b.put(xs[i]).put(uint8_t(9)).put(ys[i]).put(uint8_t(i % 3));
            for (int k = 0; k < i % 3; ++k) b.put(int16_t(-1));
            b.put(zs[i]);
        }
        for (int e = 0; e < 2; ++e) b.put(int32_t(e)).put(uint32_t(e + 1)).put(uint8_t(1)).put(2.5);
        for (const auto& f : faces) {
            b.put(uint16_t(f.size()));
            for (int16_t v : f) b.put(v);
            b.put(0.25f);
        }
        expect_same(expect, parse(b.s, Format::ply), big ? "big endian" : "little endian");
    }
    // the same as ascii
    char header[1024];
    std::snprintf(header, sizeof header, header_fmt, "ascii");
    std::string a = header;
    a += "0.5 9 0.1 0 -3\n-1.25 9 0.2 1 -1 0\n3 9 -0.3 2 -1 -1 7\n1e-3 9 4 0 32000\n2.0 9 5.5 1 -1 1\n";
    a += "0 1 1 2.5\n1 2 1 2.5\n3 0 1 2 0.25\n4 1 2 3 4 0.25\n3 4 3 0 0.25\n";
    expect_same(expect, parse(a, Format::ply), "ascii");
    // CRLF line ends in the header and body
    std::string crlf;
    for (char c : a) {
        if (c == '\n') crlf += '\r';
        crlf += c;
    }
    expect_same(expect, parse(crlf, Format::ply), "ascii crlf");
}

TEST_F(IoTest, PlyFaceElementBeforeVertices) {
    std::string s =
        "ply\nformat ascii 1.0\nelement face 1\nproperty list uchar uint vertex_indices\n"
        "element vertex 3\nproperty float x\nproperty float y\nproperty float z\nend_header\n"
        "3 2 1 0\n0 0 0\n1 0 0\n0 1 0\n";
    Mesh m = parse(s, Format::ply);
    EXPECT_EQ(m.triangles, (std::vector<uint32_t>{2, 1, 0}));
    EXPECT_EQ(m.positions.size(), 9u);
}

TEST_F(IoTest, PlyTriangleStrips) {
    // Stanford-style strips: -1 restarts; every other triangle flipped; corner-turning repeats dropped.
    const std::string head =
        "ply\nformat %s 1.0\nelement vertex 5\nproperty float x\nproperty float y\nproperty float z\n"
        "element tristrips 1\nproperty list int int vertex_indices\nend_header\n";
    const std::vector<int32_t> strip = {0, 1, 2, 3, -1, 2, 3, 4, 4, -1, 1};
    const std::vector<uint32_t> expect = {0, 1, 2, 2, 1, 3, 2, 3, 4};
    char h[512];
    std::snprintf(h, sizeof h, head.c_str(), "ascii");
    std::string a = std::string(h) + "0 0 0\n1 0 0\n0 1 0\n1 1 0\n2 1 0\n" + std::to_string(strip.size());
    for (int32_t v : strip) a += " " + std::to_string(v);
    a += "\n";
    EXPECT_EQ(parse(a, Format::ply).triangles, expect);
    std::snprintf(h, sizeof h, head.c_str(), "binary_big_endian");
    Bytes b;
    b.big = true;
    b.s = h;
    for (float f : {0.f, 0.f, 0.f, 1.f, 0.f, 0.f, 0.f, 1.f, 0.f, 1.f, 1.f, 0.f, 2.f, 1.f, 0.f}) b.put(f);
    b.put(int32_t(strip.size()));
    for (int32_t v : strip) b.put(v);
    EXPECT_EQ(parse(b.s, Format::ply).triangles, expect);
    b.s.replace(b.s.size() - 4, 4, std::string("\xff\xff\xff\xfe", 4));  // -2
    expect_parse_error(b.s, Format::ply, "vertex index -2 out of range");
}

TEST_F(IoTest, ObjCornerFormsNegativeIndicesAndPolygons) {
    std::string s =
        "# comment\nmtllib x.mtl\no thing\nv 0 0 0\nv 1 0 0 1.0\nv 1 1 0 0.5 0.5 0.5\nv 0 1 0\n"
        "vt 0 0\nvt 1 0\nvn 0 0 1\ng group\nusemtl m\ns 1\n"
        "f 1/1/1 2/2/1 3/2/1 4/1/1\n"  // quad -> two triangles
        "f -4//1 -3//1 -2//1\n"        // relative
        "f 4/2 3/1 2/1\n"
        "\tf  1   2   3  \r\n"
        "l 1 2\nvp 0.1\n";
    Mesh m = parse(s, Format::obj);
    EXPECT_EQ(m.triangles, (std::vector<uint32_t>{0, 1, 2, 0, 2, 3, 0, 1, 2, 3, 2, 1, 0, 1, 2}));
    EXPECT_EQ(m.positions, (std::vector<float>{0, 0, 0, 1, 0, 0, 1, 1, 0, 0, 1, 0}));
    // faces may name vertices defined further down
    Mesh fwd = parse("f 1 2 3\nv 0 0 0\nv 1 0 0\nv 0 1 0\n", Format::obj);
    EXPECT_EQ(fwd.num_triangles(), 1u);
}

TEST_F(IoTest, OffVariants) {
    const std::vector<float> pos = {0, 0, 0, 1, 0, 0, 1, 1, 0, 0, 1, 0};
    const std::vector<uint32_t> quad = {0, 1, 2, 0, 2, 3};
    std::string coff =
        "# a comment\n\nCOFF\n# counts follow\n4 1 4\n0 0 0 255 0 0 255\n1 0 0 0 255 0 255 # trailing\n"
        "1 1 0 0 0 255 255\n\n0 1 0 9 9 9 9\n4 0 1 2 3 1.0 0.0 0.0\n";
    Mesh a = parse(coff, Format::off);
    EXPECT_EQ(a.positions, pos);
    EXPECT_EQ(a.triangles, quad);
    Mesh b =
        parse("NOFF 4 2 0\n0 0 0 0 0 1\n1 0 0 0 0 1\n1 1 0 0 0 1\n0 1 0 0 0 1\n3 0 1 2\n3 0 2 3 255 0 0\n",
              Format::off);
    EXPECT_EQ(b.positions, pos);
    EXPECT_EQ(b.triangles, quad);
    Mesh c = parse("OFF\r\n4 2 5\r\n0 0 0\r\n1 0 0\r\n1 1 0\r\n0 1 0\r\n3 0 1 2\r\n3 0 2 3", Format::off);
    EXPECT_EQ(c.triangles, quad);
    expect_parse_error("4OFF\n1 1 0\n0 0 0 0\n", Format::off, "not supported");
    expect_parse_error("OFF BINARY\n", Format::off, "binary OFF");
}

TEST_F(IoTest, StlAsciiAndBinaryDetection) {
    Mesh m = small_quad();
    // Binary file whose header starts with "solid" (as some exporters write).
    Bytes b;
    b.s = std::string("solid exported by some CAD tool");
    b.s.resize(80, ' ');
    b.put(uint32_t(2));
    for (std::size_t t = 0; t < 2; ++t) {
        for (int k = 0; k < 3; ++k) b.put(0.0f);
        for (int c = 0; c < 3; ++c)
            for (int k = 0; k < 3; ++k)
                b.put(m.positions[3 * m.triangles[3 * t + std::size_t(c)] + std::size_t(k)]);
        b.put(uint16_t(0));
    }
    expect_same(m, parse(b.s, Format::stl), "binary starting with solid");
    // ...even when the first triangle's bytes happen to read as "facet"
    std::string tricky = b.s;
    std::memcpy(&tricky[6], "\nfacet", 6);
    expect_same(m, parse(tricky, Format::stl), "binary whose header reads like ascii");
    // trailing junk after the records is tolerated when the header is not "solid"
    std::string padded = b.s;
    padded[0] = 'X';
    padded += std::string(7, '\0');
    expect_same(m, parse(padded, Format::stl), "binary with trailing bytes");
    // upper-case ascii, two solids, a quad facet
    std::string ascii =
        "SOLID one\nFACET NORMAL 0 0 1\nOUTER LOOP\nVERTEX 0 0 0\nVERTEX 1 0 0\nVERTEX 1 1 "
        "0\nENDLOOP\nENDFACET\n"
        "ENDSOLID one\nsolid two\n facet normal 0 0 1\n  outer loop\n   vertex 0 0 0\n   vertex 1 1 0\n"
        "   vertex 0 1 0\n  endloop\n endfacet\nendsolid two\n";
    expect_same(m, parse(ascii, Format::stl), "ascii");
    Mesh q = parse(
        "solid q\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 1 1 0\nvertex 0 1 0\n"
        "endloop\nendfacet\n",  // endsolid missing: tolerated
        Format::stl);
    expect_same(m, q, "ascii quad");
    // truncated binary
    expect_parse_error(padded.substr(0, 120), Format::stl, "truncated binary STL", "byte 80");
    expect_parse_error("solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 nan\n", Format::stl,
                       "non-finite", "line 5");
    expect_parse_error("solid x\nendsolid x\n", Format::stl, "no triangles");
    expect_parse_error("hello", Format::stl, "not an STL file");
}

TEST_F(IoTest, GzipMultiMemberAndPlainNames) {
    Mesh t = make_torus(800);
    write_mesh(path("t.obj"), t);
    std::string text = read_file(path("t.obj"));
    std::size_t cut = text.size() / 3;
    std::string two = gzip(text.substr(0, cut)) + gzip(text.substr(cut));
    expect_same(t, read_mesh(write_file("multi.obj.gz", two)), "two-member gzip");
    // gzip content under a plain name is recognised by its magic
    expect_same(t, read_mesh(write_file("sneaky.obj", gzip(text))), "gzip without .gz");
    // a binary STL whose header happens to begin with the gzip magic is still read as STL
    write_mesh(path("magic.stl"), small_quad());
    std::string stl = read_file(path("magic.stl"));
    stl[0] = '\x1f';
    stl[1] = '\x8b';
    expect_same(small_quad(), read_mesh(write_file("magic.stl", stl)), "STL with gzip-like header");
    // a tiny file that expands a lot (ISIZE well above the compressed size)
    std::string big(3 << 20, ' ');
    std::string zeros_obj = "v 0 0 0\nv 1 0 0\nv 0 1 0\n" + big + "f 1 2 3\n";
    Mesh z = read_mesh(write_file("spaces.obj.gz", gzip(zeros_obj)));
    EXPECT_EQ(z.num_triangles(), 1u);
}

// ---------------------------------------------------------------- bad inputs

TEST_F(IoTest, MissingEmptyAndUnknown) {
    expect_input_error([&] { read_mesh(path("nothing.ply")); }, "no such file", path("nothing.ply"));
    std::string empty = write_file("empty.ply", "");
    expect_input_error([&] { read_mesh(empty); }, "empty file", empty);
    for (const char* n : {"empty.obj", "empty.off", "empty.stl"}) {
        std::string p = write_file(n, "");
        expect_input_error([&] { read_mesh(p); }, "empty file", p);
    }
    std::string xyz = write_file("m.xyz", kSmallPly);
    expect_input_error([&] { read_mesh(xyz); }, "unknown extension", xyz);
    expect_input_error([&] { read_mesh(dir_ + "/"); }, "extension", dir_ + "/");
    ::mkdir(path("folder.ply").c_str(), 0755);
    expect_input_error([&] { read_mesh(path("folder.ply")); }, "directory", path("folder.ply"));
    ::rmdir(path("folder.ply").c_str());
}

TEST_F(IoTest, BadGzip) {
    std::string junk = write_file("junk.ply.gz", "this is not gzip at all, just text");
    expect_input_error([&] { read_mesh(junk); }, "not a gzip file", junk);
    std::string z = gzip(kSmallPly);
    std::string trunc = write_file("trunc.ply.gz", z.substr(0, z.size() - 9));
    expect_input_error([&] { read_mesh(trunc); }, "gzip", trunc);
    std::string flipped = z;
    flipped[z.size() / 2] = static_cast<char>(flipped[z.size() / 2] ^ 0x55);
    std::string corrupt = write_file("corrupt.ply.gz", flipped);
    expect_input_error([&] { read_mesh(corrupt); }, "gzip", corrupt);
    std::string trailing = write_file("trail.ply.gz", z + "garbage!garbage!garbage!");
    expect_input_error([&] { read_mesh(trailing); }, "garbage", trailing);
    std::string empty_member = write_file("e.ply.gz", gzip(""));
    expect_input_error([&] { read_mesh(empty_member); }, "empty file", empty_member);
    EXPECT_NO_THROW(read_mesh(write_file("ok.ply.gz", z)));
}

TEST_F(IoTest, BadPly) {
    expect_parse_error("plx\nformat ascii 1.0\nend_header\n", Format::ply, "bad magic", "line 1");
    expect_parse_error("ply\nformat ascii 1.0\nelement vertex 3\n", Format::ply, "end_header");
    expect_parse_error("ply\nformat binary_middle_endian 1.0\nend_header\n", Format::ply, "encoding",
                       "line 2");
    expect_parse_error("ply\nformat ascii 1.0\nelement vertex 1\nproperty float128 x\nend_header\n",
                       Format::ply, "malformed property", "line 4");
    expect_parse_error("ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\n0\n",
                       Format::ply, "lacks scalar x, y and z", "line 3");
    // ascii body problems, each with its line
    std::string small = kSmallPly;
    auto replace = [](std::string s, const std::string& from, const std::string& to) {
        return s.replace(s.find(from), from.size(), to);
    };
    expect_parse_error(replace(small, "1 1 0\n", "1 nan 0\n"), Format::ply, "non-finite", "line 12");
    expect_parse_error(replace(small, "1 1 0\n", "1 inf 0\n"), Format::ply, "non-finite", "line 12");
    expect_parse_error(replace(small, "1 1 0\n", "1 1.5.3 0\n"), Format::ply, "malformed number", "line 12");
    expect_parse_error(replace(small, "3 0 2 3\n", "3 0 2 4\n"), Format::ply, "out of range", "line 15");
    expect_parse_error(replace(small, "3 0 2 3\n", "3 0 -2 1\n"), Format::ply, "out of range", "line 15");
    expect_parse_error(replace(small, "3 0 2 3\n", "2 0 2\n"), Format::ply, "fewer than three", "line 15");
    expect_parse_error(replace(small, "3 0 2 3\n", "3 0 2 x\n"), Format::ply, "malformed integer", "line 15");
    expect_parse_error(replace(small, "3 0 2 3\n", "3 0 2\n"), Format::ply, "unexpected end of file");
    expect_parse_error(replace(small, "element face 2", "element face 0"), Format::ply, "no triangles");
    // A lying header: counts far beyond what the body holds are refused before allocating.
    expect_parse_error(replace(small, "element vertex 4", "element vertex 5000000000"), Format::ply,
                       "too many vertices");
    expect_parse_error(replace(small, "element vertex 4", "element vertex 400000000"), Format::ply,
                       "more data than the file holds");
    expect_parse_error(replace(small, "element face 2", "element face 99999999999999"), Format::ply,
                       "more data than the file holds");
}

TEST_F(IoTest, BadBinaryPly) {
    Mesh t = make_torus(1000);
    write_mesh(path("t.ply"), t);
    std::string good = read_file(path("t.ply"));
    std::size_t body = good.find("end_header\n") + 11;
    // truncated body: the error names the byte where the short record starts
    expect_parse_error(good.substr(0, good.size() - 5), Format::ply, "truncated body: face",
                       "byte " + std::to_string(good.size() - 13));
    // a header that lies about a huge face count
    std::string lying = good;
    std::string from = "element face " + std::to_string(t.num_triangles());
    lying.replace(lying.find(from), from.size(), "element face 4294967295");
    expect_parse_error(lying, Format::ply, "more data than the file holds");
    // a quad as the last face (count byte 4) runs past the end
    std::string quads = good;
    std::size_t faces = body + 12 * t.num_vertices();
    quads[faces + 13 * (t.num_triangles() - 1)] = 4;
    expect_parse_error(quads, Format::ply, "truncated body: face", "byte");
    // NaN coordinate at vertex 5
    std::string nan = good;
    float q = std::numeric_limits<float>::quiet_NaN();
    std::memcpy(&nan[body + 5 * 12 + 4], &q, 4);
    expect_parse_error(nan, Format::ply, "non-finite", "byte " + std::to_string(body + 5 * 12));
    // index out of range in face 3
    std::string range = good;
    int32_t big = int32_t(t.num_vertices());
    std::memcpy(&range[faces + 3 * 13 + 1 + 4], &big, 4);
    expect_parse_error(range, Format::ply, "out of range", "byte " + std::to_string(faces + 3 * 13));
    int32_t neg = -1;
    std::memcpy(&range[faces + 3 * 13 + 1 + 4], &neg, 4);
    expect_parse_error(range, Format::ply, "vertex index -1 out of range");
    // a 2-corner face
    std::string two = good;
    two[faces + 13] = 2;
    expect_parse_error(two, Format::ply, "fewer than three corners", "byte " + std::to_string(faces + 13));
    // general (non-fast) path: big endian with the same defects
    std::string be =
        "ply\nformat binary_big_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
        "property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n";
    Bytes b;
    b.big = true;
    b.s = be;
    for (int i = 0; i < 9; ++i) b.put(float(i));
    b.put(uint8_t(3)).put(int32_t(0)).put(int32_t(1)).put(int32_t(3));
    expect_parse_error(b.s, Format::ply, "out of range", "byte");
    expect_parse_error(b.s.substr(0, b.s.size() - 3), Format::ply, "truncated body");
    expect_parse_error(b.s.substr(0, b.s.size() - 13), Format::ply, "more data than the file holds");
}

// Large binary PLYs of triangles (uchar count, int indices) are checked and copied in parallel; a
// quad or a bad index anywhere sends the file through the record-by-record loop: same mesh, same error.
TEST_F(IoTest, LargeBinaryPlyAllTrianglesOrNot) {
    Mesh t = make_torus(140000);
    ASSERT_GE(t.num_triangles(), 65536u);
    write_mesh(path("t.ply"), t);
    const std::string good = read_file(path("t.ply"));
    expect_same(t, parse(good, Format::ply), "all triangles");
    const std::size_t body = good.find("end_header\n") + 11, faces = body + 12 * t.num_vertices();
    // a late face with an index out of range: the byte of its record
    const std::size_t late = 100000;
    std::string range = good;
    const int32_t big = int32_t(t.num_vertices());
    std::memcpy(&range[faces + late * 13 + 1 + 8], &big, 4);
    expect_parse_error(range, Format::ply, "out of range", "byte " + std::to_string(faces + late * 13));
    // a quad in the middle (the records after it shift by 4 bytes): fan-triangulated in place
    std::string quad = good.substr(0, faces + late * 13);
    quad += char(4);
    const uint32_t* f = &t.triangles[3 * late];
    const uint32_t four[4] = {f[0], f[1], f[2], f[1]};
    quad.append(reinterpret_cast<const char*>(four), 16);
    quad += good.substr(faces + (late + 1) * 13);
    Mesh want = t;
    want.triangles.insert(want.triangles.begin() + 3 * (late + 1), {f[0], f[2], f[1]});
    expect_same(want, parse(quad, Format::ply), "one quad");
}

TEST_F(IoTest, BadObj) {
    expect_parse_error("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n", Format::obj, "out of range", "line 4");
    expect_parse_error("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 0\n", Format::obj, "index 0", "line 4");
    expect_parse_error("v 0 0 0\nv 1 0 0\nv 0 1 0\nf -4 -1 -2\n", Format::obj, "before the first", "line 4");
    expect_parse_error("v 0 0 0\nv 1 0 0\nf 1 2\n", Format::obj, "fewer than three corners", "line 3");
    expect_parse_error("v 0 0 0\nv 1 nan 0\nv 0 1 0\nf 1 2 3\n", Format::obj, "non-finite", "line 2");
    expect_parse_error("v 0 0 0\nv 1 0 0x\nv 0 1 0\nf 1 2 3\n", Format::obj, "malformed number", "line 2");
    expect_parse_error("v 0 0\n", Format::obj, "fewer than three coordinates", "line 1");
    expect_parse_error("v 0 0 0\nv 1 0 0\nv 0 1 0\nf\n", Format::obj, "fewer than three corners", "line 4");
    expect_parse_error("v\n", Format::obj, "fewer than three coordinates", "line 1");
    expect_parse_error("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 a\n", Format::obj, "malformed face corner",
                       "line 4");
    expect_parse_error("v 0 0 0\nv 1 0 0\nv 0 1 0\n", Format::obj, "no triangles");
    expect_parse_error("# only a comment\n", Format::obj, "no triangles");
}

TEST_F(IoTest, BadOff) {
    expect_parse_error("OFX\n3 1 0\n", Format::off, "bad magic", "line 1");
    expect_parse_error("OFF\n3 1\n0 0 0\n1 0 0\n0 1 0\n3 0 1 3\n", Format::off, "out of range", "line 6");
    expect_parse_error("OFF\n3 1\n0 0 0\n1 0 0\n0 1 0\n2 0 1\n", Format::off, "fewer than three", "line 6");
    expect_parse_error("OFF\n3 1\n0 0 0\n1 0 inf\n0 1 0\n3 0 1 2\n", Format::off, "non-finite", "line 4");
    expect_parse_error("OFF\n3 1\n0 0 0\n1 0 0\n", Format::off, "more than the");
    expect_parse_error("OFF\n3 1\n0 0 0\n1 0 0\n0 1 0\n3 0 1\n", Format::off, "fewer indices", "line 6");
    expect_parse_error("OFF\n3 2\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n", Format::off, "unexpected end of file");
    expect_parse_error("OFF\n3000000000 1\n", Format::off, "more than the");
    expect_parse_error("OFF\n3 0\n0 0 0\n1 0 0\n0 1 0\n", Format::off, "no triangles");
    expect_parse_error("OFF\nthree 1\n", Format::off, "malformed counts", "line 2");
}

// ---------------------------------------------------------------- output failures

TEST_F(IoTest, UnwritableOutputThrowsAndLeavesNothing) {
    Mesh m = small_quad();
    try {
        write_mesh(path("no/such/folder/out.ply"), m);
        ADD_FAILURE() << "no OutputError";
    } catch (const OutputError& e) {
        EXPECT_EQ(e.file(), path("no/such/folder/out.ply"));
        EXPECT_NE(std::string(e.what()).find("does not exist"), std::string::npos) << e.what();
    }
    write_file("plain_file", "x");
    EXPECT_THROW(write_mesh(path("plain_file/out.ply"), m), OutputError);
    EXPECT_THROW(write_mesh(path("out.xyz"), m), OutputError);
    ::mkdir(path("sub.ply").c_str(), 0755);
    EXPECT_THROW(write_mesh(path("sub.ply"), m), OutputError);
    ::rmdir(path("sub.ply").c_str());
    Mesh broken = m;
    broken.triangles[4] = 17;
    EXPECT_THROW(write_mesh(path("broken.ply"), broken), OutputError);
    if (::geteuid() != 0) {  // root ignores permissions
        ::mkdir(path("ro").c_str(), 0555);
        try {
            write_mesh(path("ro/out.ply"), m);
            ADD_FAILURE() << "no OutputError";
        } catch (const OutputError& e) {
            EXPECT_NE(std::string(e.what()).find("permission denied"), std::string::npos) << e.what();
        }
        ::rmdir(path("ro").c_str());
    }
    EXPECT_EQ(list_dir(), std::vector<std::string>{"plain_file"});
}

TEST_F(IoTest, WritingThroughSymlinkReplacesTheTarget) {
    write_mesh(path("real.obj"), make_torus(300));
    ASSERT_EQ(::symlink(path("real.obj").c_str(), path("link.obj").c_str()), 0);
    write_mesh(path("link.obj"), small_quad());
    struct stat st {};
    ASSERT_EQ(::lstat(path("link.obj").c_str(), &st), 0);
    EXPECT_TRUE(S_ISLNK(st.st_mode));
    expect_same(small_quad(), read_mesh(path("real.obj")), "through the link");
    EXPECT_EQ(list_dir().size(), 2u);
}

TEST_F(IoTest, DiskFullIsReported) {
    // Symlink "x.ply" -> /dev/full: the target is a device, written in place, and every write fails.
    if (!std::ifstream("/dev/full").good()) GTEST_SKIP() << "/dev/full is absent";
    std::string link = path("full.ply");
    ASSERT_EQ(::symlink("/dev/full", link.c_str()), 0);
    Mesh t = make_torus(200000);  // more than one output buffer
    try {
        write_mesh(link, t);
        ADD_FAILURE() << "no OutputError";
    } catch (const OutputError& e) {
        EXPECT_EQ(e.file(), link);
        EXPECT_NE(std::string(e.what()).find("disk full"), std::string::npos) << e.what();
    }
    EXPECT_EQ(list_dir(), std::vector<std::string>{"full.ply"});
}

// ---------------------------------------------------------------- real meshes

TEST_F(IoTest, SharedMeshesRoundTrip) {
    std::string dir = std::string(MESHCVD_SHARED_DIR) + "/meshes";
    DIR* d = ::opendir(dir.c_str());
    if (!d) GTEST_SKIP() << dir << " is absent";
    std::vector<std::string> names;
    while (dirent* e = ::readdir(d)) {
        std::string n = e->d_name;
        if (n.size() > 4 && n.compare(n.size() - 4, 4, ".ply") == 0) names.push_back(n);
    }
    ::closedir(d);
    std::sort(names.begin(), names.end());
    ASSERT_FALSE(names.empty());
    // The largest (16 MB dragon) takes seconds through ascii formats; under sanitizers keep it small.
    const off_t limit = kSanitized ? (1 << 20) : (64 << 20);  // every shared mesh in the optimized build
    int done = 0, skipped = 0;
    for (const std::string& n : names) {
        struct stat st {};
        ::stat((dir + "/" + n).c_str(), &st);
        if (st.st_size > limit) {
            ++skipped;
            continue;
        }
        Mesh m = read_mesh(dir + "/" + n);
        ASSERT_GT(m.num_triangles(), 0u) << n;
        for (const char* ext : {".ply", ".obj", ".off", ".stl", ".ply.gz"}) {
            std::string p = path("rt" + std::string(ext));
            write_mesh(p, m);
            expect_same(std::string(ext) == ".stl" ? welded(m) : m, read_mesh(p), n + " via " + ext);
            std::remove(p.c_str());
        }
        ++done;
    }
    if (skipped > 0)
        std::printf("note: %d shared meshes over %lld bytes not round-tripped in this sanitizer build "
                    "(the optimized build does all)\n", skipped, static_cast<long long>(limit));
    EXPECT_GT(done, 5);
}
