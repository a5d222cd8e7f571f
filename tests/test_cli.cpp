// Drives the meshcvd command itself: exit codes, one-line errors, no output left on failure,
// conversion, coarsening end to end, determinism across thread counts.
#include <gtest/gtest.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <string>

#include "meshcvd/generate.hpp"
#include "meshcvd/io.hpp"
#include "meshcvd/quality.hpp"

namespace {

struct CmdResult {
    int code;
    std::string out, err;
};

std::string tmpdir() {
    static std::string dir = [] {
        char tmpl[] = "/tmp/meshcvd_cli_XXXXXX";
        const char* d = mkdtemp(tmpl);
        return std::string(d ? d : "/tmp");
    }();
    return dir;
}

std::string slurp(const std::string& path) {
    std::ifstream f(path, std::ios::binary);
    std::stringstream s;
    s << f.rdbuf();
    return s.str();
}

bool exists(const std::string& p) {
    struct stat st;
    return stat(p.c_str(), &st) == 0;
}

CmdResult run(const std::string& args) {
    std::string o = tmpdir() + "/stdout.txt", e = tmpdir() + "/stderr.txt";
    std::string cmd = std::string(MESHCVD_CLI) + " " + args + " >" + o + " 2>" + e + " </dev/null";
    int status = std::system(cmd.c_str());
    CmdResult r;
    r.code = WIFEXITED(status) ? WEXITSTATUS(status) : 128;
    r.out = slurp(o);
    r.err = slurp(e);
    return r;
}

int lines(const std::string& s) {
    int n = 0;
    for (char c : s) n += c == '\n';
    return n;
}

// A small closed input written once for the tests that coarsen.
std::string torus_file() {
    static std::string p = [] {
        std::string path = tmpdir() + "/torus.ply";
        meshcvd::write_mesh(path, meshcvd::make_torus(20000, 0.35, 0.6, 3));
        return path;
    }();
    return p;
}

void expect_one_error_line(const CmdResult& r, int code, const std::string& must_contain) {
    EXPECT_EQ(r.code, code) << r.err;
    EXPECT_EQ(lines(r.err), 1) << r.err;
    EXPECT_EQ(r.err.rfind("meshcvd: ", 0), 0u) << r.err;
    EXPECT_NE(r.err.find(must_contain), std::string::npos) << r.err;
}

TEST(Cli, HelpAndVersion) {
    CmdResult h = run("--help");
    EXPECT_EQ(h.code, 0);
    for (const char* opt : {"--seed", "--threads", "--quiet", "--json", "--placement", "--items", "--gradation",
                            "--preserve-topology", "--clusters", "--stats", "--demo"})
        EXPECT_NE(h.out.find(opt), std::string::npos) << opt;
    CmdResult v = run("--version");
    EXPECT_EQ(v.code, 0);
    EXPECT_NE(v.out.find("meshcvd"), std::string::npos);
}

TEST(Cli, UsageErrorsExit2) {
    EXPECT_EQ(run("--no-such-option").code, 2);
    EXPECT_EQ(run(torus_file() + " -n notanumber -o " + tmpdir() + "/x.ply").code, 2);
    EXPECT_EQ(run("").code, 2);
    EXPECT_FALSE(exists(tmpdir() + "/x.ply"));
}

TEST(Cli, BadInputExit1WithOneLine) {
    std::string out = tmpdir() + "/never.ply";
    expect_one_error_line(run(tmpdir() + "/missing.ply -o " + out), 1, "missing.ply");
    std::ofstream(tmpdir() + "/empty.ply").close();
    expect_one_error_line(run(tmpdir() + "/empty.ply -o " + out), 1, "empty.ply");
    std::ofstream(tmpdir() + "/mesh.xyz") << "1 2 3\n";
    expect_one_error_line(run(tmpdir() + "/mesh.xyz -o " + out), 1, "mesh.xyz");
    std::ofstream(tmpdir() + "/nan.obj") << "v 0 0 0\nv 1 0 nan\nv 0 1 0\nf 1 2 3\n";
    expect_one_error_line(run(tmpdir() + "/nan.obj -o " + out), 1, "nan.obj");
    std::ofstream(tmpdir() + "/range.obj") << "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n";
    expect_one_error_line(run(tmpdir() + "/range.obj -o " + out), 1, "range.obj");
    std::ofstream(tmpdir() + "/notris.obj") << "v 0 0 0\nv 1 0 0\nv 0 1 0\n";
    expect_one_error_line(run(tmpdir() + "/notris.obj -o " + out), 1, "notris.obj");
    EXPECT_FALSE(exists(out));
}

TEST(Cli, UnwritableOutputExit1) {
    CmdResult r = run(torus_file() + " -o " + tmpdir() + "/no/such/folder/out.ply");
    expect_one_error_line(r, 1, "out.ply");
    EXPECT_FALSE(exists(tmpdir() + "/no"));
}

TEST(Cli, ImpossibleNExit1) {
    std::string out = tmpdir() + "/imp.ply";
    CmdResult r = run(torus_file() + " -n 2 -o " + out);
    expect_one_error_line(r, 1, "N");
    EXPECT_FALSE(exists(out));
    r = run(torus_file() + " -n 0 -o " + out);
    EXPECT_NE(r.code, 0);
    EXPECT_FALSE(exists(out));
}

TEST(Cli, ConvertIsExact) {
    meshcvd::Mesh in = meshcvd::read_mesh(torus_file());
    for (const char* ext : {".obj", ".off", ".ply", ".obj.gz"}) {
        std::string out = tmpdir() + "/conv" + ext;
        CmdResult r = run(torus_file() + " -o " + out + " --quiet");
        ASSERT_EQ(r.code, 0) << r.err;
        EXPECT_TRUE(r.out.empty());
        meshcvd::Mesh back = meshcvd::read_mesh(out);
        EXPECT_EQ(back.positions, in.positions) << ext;
        EXPECT_EQ(back.triangles, in.triangles) << ext;
    }
}

TEST(Cli, CoarsenEndToEnd) {
    std::string out = tmpdir() + "/coarse.ply", cl = tmpdir() + "/clusters.ply";
    CmdResult r = run(torus_file() + " -n 300 -o " + out + " --clusters " + cl + " --json");
    ASSERT_EQ(r.code, 0) << r.err;
    EXPECT_EQ(r.out.front(), '{');
    EXPECT_NE(r.out.find("\"run\""), std::string::npos);
    meshcvd::Mesh m = meshcvd::read_mesh(out);
    EXPECT_EQ(m.num_vertices(), 300u);
    meshcvd::Topology t = meshcvd::check_topology(m);
    EXPECT_TRUE(t.closed && t.manifold && t.oriented);
    EXPECT_EQ(t.genus, 1);
    meshcvd::Mesh c = meshcvd::read_mesh(cl);
    EXPECT_EQ(c.num_triangles(), meshcvd::read_mesh(torus_file()).num_triangles());
}

TEST(Cli, StatsJsonKeys) {
    std::string out = tmpdir() + "/coarse_s.ply";
    ASSERT_EQ(run(torus_file() + " -n 200 -o " + out + " --quiet").code, 0);
    CmdResult r = run("stats " + torus_file() + " " + out + " --json --samples 20000");
    ASSERT_EQ(r.code, 0) << r.err;
    for (const char* k : {"\"min_angle_deg\"", "\"avg_min_angle_deg\"", "\"pct_min_angle_below_30\"", "\"q_min\"",
                          "\"q_avg\"", "\"hausdorff_pct_diag\"", "\"input\"", "\"output\"", "\"distance\""})
        EXPECT_NE(r.out.find(k), std::string::npos) << k;
    EXPECT_EQ(r.out.find("nan"), std::string::npos);
}

TEST(Cli, SameOutputForAnyThreadCount) {
    std::string a = tmpdir() + "/t1.ply", b = tmpdir() + "/t2.ply", c = tmpdir() + "/t2b.ply";
    ASSERT_EQ(run(torus_file() + " -n 500 --seed 7 --threads 1 --quiet -o " + a).code, 0);
    ASSERT_EQ(run(torus_file() + " -n 500 --seed 7 --threads 2 --quiet -o " + b).code, 0);
    ASSERT_EQ(run(torus_file() + " -n 500 --seed 7 --threads 2 --quiet -o " + c).code, 0);
    EXPECT_EQ(slurp(a), slurp(b));
    EXPECT_EQ(slurp(b), slurp(c));
    std::string d = tmpdir() + "/seed8.ply";
    ASSERT_EQ(run(torus_file() + " -n 500 --seed 8 --quiet -o " + d).code, 0);
    EXPECT_NE(slurp(a), slurp(d));
}

TEST(Cli, CleanStepsAreSwitchable) {
    meshcvd::Mesh m = meshcvd::make_torus(20000, 0.35, 0.6, 3);
    m.triangles.insert(m.triangles.end(), m.triangles.begin(), m.triangles.begin() + 3);  // one duplicate
    std::string in = tmpdir() + "/dup.ply", out = tmpdir() + "/dup_out.ply";
    meshcvd::write_mesh(in, m);
    CmdResult on = run(in + " -n 300 --json -o " + out);
    ASSERT_EQ(on.code, 0) << on.err;
    EXPECT_NE(on.out.find("\"duplicate_triangles\": 1"), std::string::npos) << on.out;
    CmdResult off = run(in + " -n 300 --json --keep-duplicates -o " + out);
    ASSERT_EQ(off.code, 0) << off.err;
    EXPECT_NE(off.out.find("\"duplicate_triangles\": 0"), std::string::npos) << off.out;
}

TEST(Cli, Demo) {
    std::string out = tmpdir() + "/demo.ply";
    CmdResult r = run("--demo -n 500 -o " + out);
    ASSERT_EQ(r.code, 0) << r.err;
    EXPECT_NE(r.out.find("Hausdorff"), std::string::npos) << r.out;
    EXPECT_EQ(meshcvd::read_mesh(out).num_vertices(), 500u);
}

}  // namespace
