// Test and benchmark meshes generated in code (see generate.hpp).
#include "meshcvd/generate.hpp"
#include "generate_detail.hpp"

#include <array>
#include <cassert>
#include <cmath>
#include <functional>
#include <random>
#include <unordered_map>

namespace meshcvd {
namespace {

constexpr double kPi = 3.14159265358979323846;

// splitmix64: a tiny, well-known generator whose output is identical on every platform (std::
// distributions are not), so generated fixtures are the same everywhere.
struct Rng {
    uint64_t s;
    explicit Rng(uint64_t seed) : s(seed * 0x9E3779B97F4A7C15ull + 0x1234567ull) {}
    uint64_t next() {
        uint64_t z = (s += 0x9E3779B97F4A7C15ull);
        z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
        z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
        return z ^ (z >> 31);
    }
    double uniform() { return (next() >> 11) * (1.0 / 9007199254740992.0); }  // [0,1)
};

void push(Mesh& m, double x, double y, double z) {
    m.positions.push_back(static_cast<float>(x));
    m.positions.push_back(static_cast<float>(y));
    m.positions.push_back(static_cast<float>(z));
}
void tri(Mesh& m, uint32_t a, uint32_t b, uint32_t c) {
    m.triangles.push_back(a);
    m.triangles.push_back(b);
    m.triangles.push_back(c);
}

// Monotone warp of [0,1] onto itself with uneven steps: dense and sparse bands alternate, so ring
// spacing varies by a factor of about (1+a)/(1-a).
double warp(double t, double a, int bands) {
    return t + a * std::sin(2 * kPi * bands * t) / (2 * kPi * bands);
}

}  // namespace

Mesh make_grid(uint32_t nx, uint32_t ny, double w, double h) {
    Mesh m;
    for (uint32_t j = 0; j <= ny; ++j)
        for (uint32_t i = 0; i <= nx; ++i) push(m, w * i / nx, h * j / ny, 0.0);
    for (uint32_t j = 0; j < ny; ++j)
        for (uint32_t i = 0; i < nx; ++i) {
            uint32_t a = j * (nx + 1) + i, b = a + 1, c = a + nx + 1, d = c + 1;
            tri(m, a, b, d);
            tri(m, a, d, c);
        }
    return m;
}

Mesh make_random_square(uint32_t num_points, uint64_t seed, double skew) {
    // A jittered grid rather than a Delaunay triangulation of free random points: every point is
    // random within its cell, the triangulation stays valid by construction, and `skew` reproduces
    // the paper's denser lower half (5.6, fig. 2).
    Rng rng(seed);
    uint32_t n = std::max<uint32_t>(2, static_cast<uint32_t>(std::sqrt(static_cast<double>(num_points))));
    Mesh m;
    for (uint32_t j = 0; j <= n; ++j)
        for (uint32_t i = 0; i <= n; ++i) {
            double u = static_cast<double>(i), v = static_cast<double>(j);
            if (i > 0 && i < n) u += (rng.uniform() - 0.5) * 0.8;
            if (j > 0 && j < n) v += (rng.uniform() - 0.5) * 0.8;
            u /= n;
            v /= n;
            if (skew > 0) v = std::pow(v, 1.0 + skew);
            push(m, u, v, 0.0);
        }
    for (uint32_t j = 0; j < n; ++j)
        for (uint32_t i = 0; i < n; ++i) {
            uint32_t a = j * (n + 1) + i, b = a + 1, c = a + n + 1, d = c + 1;
            if (rng.next() & 1) {
                tri(m, a, b, d);
                tri(m, a, d, c);
            } else {
                tri(m, a, b, c);
                tri(m, b, d, c);
            }
        }
    return m;
}

Mesh make_torus(uint32_t num_triangles, double r, double irregular, uint64_t seed) {
    Rng rng(seed);
    // nu * nv * 2 = num_triangles with nu / nv = 1 / r (cells roughly square).
    double nv_d = std::sqrt(num_triangles * r / 2.0);
    uint32_t nv = std::max<uint32_t>(3, static_cast<uint32_t>(std::lround(nv_d)));
    uint32_t nu = std::max<uint32_t>(3, static_cast<uint32_t>(std::lround(num_triangles / (2.0 * nv))));
    double a = std::min(0.9, std::max(0.0, irregular)) * 0.8;
    Mesh m;
    m.positions.reserve(3ull * nu * nv);
    for (uint32_t i = 0; i < nu; ++i)
        for (uint32_t j = 0; j < nv; ++j) {
            double s = (i + (rng.uniform() - 0.5) * irregular * 0.6) / nu;
            double t = (j + (rng.uniform() - 0.5) * irregular * 0.6) / nv;
            double u = 2 * kPi * warp(s, a, 3), v = 2 * kPi * warp(t, a, 2);
            double rr = 1.0 + r * std::cos(v);
            push(m, rr * std::cos(u), rr * std::sin(u), r * std::sin(v));
        }
    auto id = [&](uint32_t i, uint32_t j) { return (i % nu) * nv + (j % nv); };
    m.triangles.reserve(6ull * nu * nv);
    for (uint32_t i = 0; i < nu; ++i)
        for (uint32_t j = 0; j < nv; ++j) {
            uint32_t p = id(i, j), q = id(i + 1, j), s = id(i + 1, j + 1), t = id(i, j + 1);
            if (irregular > 0 && (rng.next() & 1)) {
                tri(m, p, q, t);
                tri(m, q, s, t);
            } else {
                tri(m, p, q, s);
                tri(m, p, s, t);
            }
        }
    return m;
}

Mesh make_sphere(uint32_t num_triangles, double irregular, uint64_t seed) {
    Rng rng(seed);
    // Latitude-longitude sphere: the poles are fans of high valence, as in the paper's fig. 4.
    uint32_t nlat = std::max<uint32_t>(3, static_cast<uint32_t>(std::sqrt(num_triangles / 4.0)));
    uint32_t nlon = std::max<uint32_t>(3, num_triangles / (2 * nlat));
    Mesh m;
    push(m, 0, 0, 1);  // north pole
    for (uint32_t i = 1; i < nlat; ++i) {
        double s = static_cast<double>(i) / nlat;
        // irregular: latitude rings bunch up towards the north pole.
        double th = kPi * std::pow(s, 1.0 + irregular);
        for (uint32_t j = 0; j < nlon; ++j) {
            double ph = 2 * kPi * (j + (i > 0 ? (rng.uniform() - 0.5) * irregular * 0.6 : 0)) / nlon;
            push(m, std::sin(th) * std::cos(ph), std::sin(th) * std::sin(ph), std::cos(th));
        }
    }
    push(m, 0, 0, -1);  // south pole
    uint32_t south = static_cast<uint32_t>(m.num_vertices() - 1);
    auto id = [&](uint32_t ring, uint32_t j) { return 1 + (ring - 1) * nlon + (j % nlon); };
    for (uint32_t j = 0; j < nlon; ++j) tri(m, 0, id(1, j), id(1, j + 1));
    for (uint32_t i = 1; i + 1 < nlat; ++i)
        for (uint32_t j = 0; j < nlon; ++j) {
            uint32_t p = id(i, j), q = id(i + 1, j), s = id(i + 1, j + 1), t = id(i, j + 1);
            tri(m, p, q, s);
            tri(m, p, s, t);
        }
    for (uint32_t j = 0; j < nlon; ++j) tri(m, south, id(nlat - 1, j + 1), id(nlat - 1, j));
    return m;
}

namespace detail {

// Marching tetrahedra over the Freudenthal (Kuhn) split of a regular grid: the six tetrahedra of
// every cube share the main diagonal, so neighbouring cubes agree on shared faces and the surface is
// closed and manifold as long as no grid value is exactly zero (values are nudged off zero).
Mesh polygonize(const std::function<double(double, double, double)>& f, const std::array<double, 3>& lo,
                const std::array<double, 3>& hi, uint32_t res) {
    const uint32_t n = res;
    const double dx = (hi[0] - lo[0]) / n, dy = (hi[1] - lo[1]) / n, dz = (hi[2] - lo[2]) / n;
    auto node = [&](uint32_t i, uint32_t j, uint32_t k) { return (static_cast<uint64_t>(k) * (n + 1) + j) * (n + 1) + i; };
    std::vector<double> val(static_cast<size_t>(n + 1) * (n + 1) * (n + 1));
    for (uint32_t k = 0; k <= n; ++k)
        for (uint32_t j = 0; j <= n; ++j)
            for (uint32_t i = 0; i <= n; ++i) {
                double v = f(lo[0] + i * dx, lo[1] + j * dy, lo[2] + k * dz);
                if (std::fabs(v) < 1e-12) v = 1e-12;
                val[node(i, j, k)] = v;
            }
    auto pos = [&](uint64_t id, double out[3]) {
        uint64_t i = id % (n + 1), j = (id / (n + 1)) % (n + 1), k = id / ((uint64_t)(n + 1) * (n + 1));
        out[0] = lo[0] + i * dx;
        out[1] = lo[1] + j * dy;
        out[2] = lo[2] + k * dz;
    };
    Mesh m;
    std::unordered_map<uint64_t, uint32_t> edge_vertex;
    auto vertex_on = [&](uint64_t a, uint64_t b) -> uint32_t {
        if (a > b) std::swap(a, b);
        uint64_t key = a * (static_cast<uint64_t>(n + 1) * (n + 1) * (n + 1)) + b;
        auto it = edge_vertex.find(key);
        if (it != edge_vertex.end()) return it->second;
        double pa[3], pb[3];
        pos(a, pa);
        pos(b, pb);
        double va = val[a], vb = val[b], t = va / (va - vb);
        uint32_t id = static_cast<uint32_t>(m.num_vertices());
        push(m, pa[0] + t * (pb[0] - pa[0]), pa[1] + t * (pb[1] - pa[1]), pa[2] + t * (pb[2] - pa[2]));
        edge_vertex.emplace(key, id);
        return id;
    };
    // Emits a triangle oriented so that its normal points towards positive f (outside).
    auto emit = [&](uint32_t a, uint32_t b, uint32_t c, uint64_t inside, uint64_t outside) {
        const float* P = m.positions.data();
        double e1[3], e2[3], nrm[3], pi[3], po[3];
        for (int d = 0; d < 3; ++d) {
            e1[d] = P[3 * b + d] - P[3 * a + d];
            e2[d] = P[3 * c + d] - P[3 * a + d];
        }
        nrm[0] = e1[1] * e2[2] - e1[2] * e2[1];
        nrm[1] = e1[2] * e2[0] - e1[0] * e2[2];
        nrm[2] = e1[0] * e2[1] - e1[1] * e2[0];
        pos(inside, pi);
        pos(outside, po);
        double dot = 0;
        for (int d = 0; d < 3; ++d) dot += nrm[d] * (po[d] - pi[d]);
        if (dot >= 0)
            tri(m, a, b, c);
        else
            tri(m, a, c, b);
    };
    static const int kTets[6][4] = {{0, 1, 3, 7}, {0, 3, 2, 7}, {0, 2, 6, 7}, {0, 6, 4, 7}, {0, 4, 5, 7}, {0, 5, 1, 7}};
    for (uint32_t k = 0; k < n; ++k)
        for (uint32_t j = 0; j < n; ++j)
            for (uint32_t i = 0; i < n; ++i) {
                uint64_t c[8];
                for (int b = 0; b < 8; ++b) c[b] = node(i + (b & 1), j + ((b >> 1) & 1), k + ((b >> 2) & 1));
                for (const auto& t : kTets) {
                    uint64_t v[4] = {c[t[0]], c[t[1]], c[t[2]], c[t[3]]};
                    uint64_t in[4], out[4];
                    int ni = 0, no = 0;
                    for (uint64_t x : v) (val[x] < 0 ? in[ni++] : out[no++]) = x;
                    if (ni == 0 || no == 0) continue;
                    if (ni == 1 || no == 1) {
                        bool single_in = ni == 1;
                        uint64_t s = single_in ? in[0] : out[0];
                        uint64_t* o = single_in ? out : in;
                        uint32_t a = vertex_on(s, o[0]), b = vertex_on(s, o[1]), cc = vertex_on(s, o[2]);
                        emit(a, b, cc, single_in ? s : o[0], single_in ? o[0] : s);
                    } else {
                        uint32_t a = vertex_on(in[0], out[0]), b = vertex_on(in[0], out[1]);
                        uint32_t cc = vertex_on(in[1], out[1]), d = vertex_on(in[1], out[0]);
                        emit(a, b, cc, in[0], out[0]);
                        emit(a, cc, d, in[1], out[0]);
                    }
                }
            }
    return m;
}

}  // namespace detail

Mesh make_double_torus(uint32_t num_triangles, uint64_t /*seed*/) {
    // Genus 2: union of two tori of major radius 1 centred at x = -1 and x = +1, as a smooth minimum.
    auto torus = [](double x, double y, double z, double cx) {
        double q = std::sqrt((x - cx) * (x - cx) + y * y) - 1.0;
        return std::sqrt(q * q + z * z) - 0.35;
    };
    auto f = [&](double x, double y, double z) {
        double a = torus(x, y, z, -0.9), b = torus(x, y, z, 0.9), k = 0.15;
        double h = std::max(k - std::fabs(a - b), 0.0) / k;
        return std::min(a, b) - h * h * k * 0.25;
    };
    // Measured: this box gives about 37 * res^2 triangles.
    uint32_t res = std::max<uint32_t>(16, static_cast<uint32_t>(std::sqrt(num_triangles / 37.0)));
    return detail::polygonize(f, {-2.5, -1.5, -0.5}, {2.5, 1.5, 0.5}, res);
}

}  // namespace meshcvd
