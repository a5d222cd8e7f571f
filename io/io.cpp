// The public entry points: format by extension, transparent gzip, and writing through a temporary
// file that is renamed into place only when everything has been written.

#include <fcntl.h>
#include <libdeflate.h>
#include <sys/stat.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <memory>

#include "io_detail.hpp"

namespace meshcvd {

namespace {

std::string lower(std::string s) {
    for (char& c : s)
        if (c >= 'A' && c <= 'Z') c = static_cast<char>(c - 'A' + 'a');
    return s;
}

std::string base_name(const std::string& path) {
    std::size_t slash = path.find_last_of('/');
    return slash == std::string::npos ? path : path.substr(slash + 1);
}

std::string dir_name(const std::string& path) {
    std::size_t slash = path.find_last_of('/');
    if (slash == std::string::npos) return ".";
    if (slash == 0) return "/";
    return path.substr(0, slash);
}

}  // namespace

Format format_from_path(const std::string& path) {
    std::string name = lower(base_name(path));
    if (detail::has_gz_extension(name)) name.resize(name.size() - 3);
    std::size_t dot = name.find_last_of('.');
    std::string ext = dot == std::string::npos ? std::string() : name.substr(dot);
    if (ext == ".ply") return Format::ply;
    if (ext == ".obj") return Format::obj;
    if (ext == ".off") return Format::off;
    if (ext == ".stl") return Format::stl;
    throw InputError(path,
                     (ext.empty() ? std::string("no file extension") : "unknown extension '" + ext + "'") +
                         " (expected .ply, .obj, .off or .stl, optionally followed by .gz)");
}

Mesh parse_mesh(const char* data, std::size_t size, Format format, const std::string& name) {
    if (size == 0) throw InputError(name, "empty file");
    switch (format) {
        case Format::ply:
            return detail::parse_ply(data, size, name);
        case Format::obj:
            return detail::parse_obj(data, size, name);
        case Format::off:
            return detail::parse_off(data, size, name);
        case Format::stl:
            return detail::parse_stl(data, size, name);
    }
    throw InputError(name, "unknown format");
}

Mesh read_mesh(const std::string& path) {
    Format format = format_from_path(path);
    detail::ByteBuffer bytes = detail::read_file_bytes(path);
    if (bytes.size() == 0) throw InputError(path, "empty file");
    // Content decides: a ".gz" name without the gzip magic is an error, and a gzip stream under a
    // plain name is decompressed anyway. Only a binary STL header could begin with the two magic
    // bytes by chance, so under a plain name a failed decompression falls back to the raw bytes.
    const bool gz_name = detail::has_gz_extension(path);
    if (detail::has_gzip_magic(bytes.data(), bytes.size())) {
        try {
            bytes = detail::gunzip(bytes.data(), bytes.size(), path);
        } catch (const InputError&) {
            if (gz_name) throw;
        }
        if (bytes.size() == 0) throw InputError(path, "empty file (after gzip decompression)");
    } else if (gz_name) {
        throw InputError(path, "not a gzip file (bad magic), although the name ends in .gz", "byte 0");
    }
    return parse_mesh(bytes.data(), bytes.size(), format, path);
}

// ---- writing ----

namespace {

std::string reason(int e) {
    switch (e) {
        case ENOSPC:
            return "disk full (no space left on device)";
        case EDQUOT:
            return "disk quota exceeded";
        case EACCES:
        case EPERM:
            return "permission denied";
        case EROFS:
            return "read-only file system";
        default:
            return std::strerror(e);
    }
}

class FdSink : public detail::Sink {
public:
    FdSink(int fd, const std::string& path) : fd_(fd), path_(path) {}
    void write(const char* data, std::size_t size) override {
        while (size > 0) {
            ssize_t r = ::write(fd_, data, size);
            if (r < 0) {
                if (errno == EINTR) continue;
                throw OutputError(path_, "write failed: " + reason(errno));
            }
            if (r == 0) throw OutputError(path_, "write failed: " + reason(ENOSPC));
            data += r;
            size -= static_cast<std::size_t>(r);
        }
    }
    void finish() override {}

private:
    int fd_;
    const std::string& path_;
};

/// Gzip output with libdeflate (level 1: twice zlib's speed at zlib's default ratio on meshes). The
/// output is buffered and compressed as one gzip member per 256 MB of uncompressed data, so files up
/// to that size (binary PLY of ~13M triangles) are single-member; larger ones are multi-member gzip
/// (RFC 1952 2.2), which gunzip, zlib and this reader accept.
class GzipSink : public detail::Sink {
public:
    static constexpr std::size_t kMember = std::size_t(256) << 20;
    GzipSink(detail::Sink& next, const std::string& path) : next_(next), path_(path) {
        compressor_ = libdeflate_alloc_compressor(1);
        if (!compressor_) throw OutputError(path_, "cannot start gzip compression (out of memory)");
    }
    ~GzipSink() override { libdeflate_free_compressor(compressor_); }
    void write(const char* data, std::size_t size) override {
        while (size > 0) {
            if (pending_.size() == kMember) member();
            std::size_t room = kMember - pending_.size();
            std::size_t k = std::min(room, size);
            if (pending_.capacity() < pending_.size() + k) {
                std::size_t want = std::min(kMember, std::max(pending_.capacity() * 2, pending_.size() + k));
                if (!pending_.reserve(want)) throw OutputError(path_, "out of memory (gzip buffer)");
            }
            std::memcpy(pending_.data() + pending_.size(), data, k);
            pending_.set_size(pending_.size() + k);
            data += k;
            size -= k;
        }
    }
    void finish() override {
        if (pending_.size() > 0 || members_ == 0) member();
        next_.finish();
    }

private:
    void member() {
        std::size_t bound = libdeflate_gzip_compress_bound(compressor_, pending_.size());
        if (packed_.capacity() < bound && !packed_.reserve(bound))
            throw OutputError(path_, "out of memory (gzip buffer)");
        std::size_t n = libdeflate_gzip_compress(compressor_, pending_.data(), pending_.size(),
                                                 packed_.data(), packed_.capacity());
        if (n == 0) throw OutputError(path_, "gzip compression failed");
        next_.write(packed_.data(), n);
        pending_.set_size(0);
        ++members_;
    }
    detail::Sink& next_;
    const std::string& path_;
    libdeflate_compressor* compressor_ = nullptr;
    detail::ByteBuffer pending_, packed_;
    std::size_t members_ = 0;
};

/// The file being written: a fresh temporary next to the target, renamed over it by commit().
/// A target that exists and is not a regular file (a pipe, /dev/stdout...) is written in place,
/// since renaming over it would replace the device instead of writing to it.
class OutputFile {
public:
    explicit OutputFile(const std::string& path) : path_(path), target_(path) {
        // Through a symlink, the file it points to is replaced (in its own folder), not the link:
        // "/dev/stdout" must never be renamed over.
        struct stat ls {};
        if (::lstat(path.c_str(), &ls) == 0 && S_ISLNK(ls.st_mode)) {
            if (char* r = ::realpath(path.c_str(), nullptr)) {
                target_ = r;
                std::free(r);
            }
        }
        struct stat st {};
        bool exists = ::stat(target_.c_str(), &st) == 0;
        if (exists && S_ISDIR(st.st_mode)) throw OutputError(path, "is a directory");
        if (exists && !S_ISREG(st.st_mode)) {
            fd_ = ::open(target_.c_str(), O_WRONLY | O_CLOEXEC);
            if (fd_ < 0) throw OutputError(path, "cannot open for writing: " + reason(errno));
            direct_ = true;
            return;
        }
        std::string dir = dir_name(target_);
        struct stat ds {};
        if (::stat(dir.c_str(), &ds) != 0) {
            int e = errno;
            throw OutputError(path, e == ENOENT || e == ENOTDIR
                                        ? "folder '" + dir + "' does not exist"
                                        : "cannot access folder '" + dir + "': " + reason(e));
        }
        if (!S_ISDIR(ds.st_mode)) throw OutputError(path, "'" + dir + "' is not a folder");
        static std::atomic<unsigned> counter{0};
        for (int attempt = 0; attempt < 100; ++attempt) {
            auto t = std::chrono::steady_clock::now().time_since_epoch().count();
            char suffix[96];
            std::snprintf(suffix, sizeof suffix, ".tmp-%ld-%u-%llx", static_cast<long>(::getpid()),
                          counter.fetch_add(1), static_cast<unsigned long long>(t) & 0xffffffULL);
            std::string name = dir + "/." + base_name(target_) + suffix;
            // 0666 lets the umask decide the mode, as for any newly created file.
            fd_ = ::open(name.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0666);
            if (fd_ >= 0) {
                tmp_ = name;
                if (exists) (void)::fchmod(fd_, st.st_mode & 07777);  // keep the replaced file's mode
                return;
            }
            if (errno != EEXIST)
                throw OutputError(path, "cannot create a file in '" + dir + "': " + reason(errno));
        }
        throw OutputError(path, "cannot create a unique temporary file in '" + dir + "'");
    }
    ~OutputFile() {
        if (fd_ >= 0) ::close(fd_);
        if (!tmp_.empty()) ::unlink(tmp_.c_str());
    }
    int fd() const { return fd_; }
    void commit() {
        if (!direct_ && ::fsync(fd_) != 0) throw OutputError(path_, "write failed: " + reason(errno));
        int fd = fd_;
        fd_ = -1;
        if (::close(fd) != 0) throw OutputError(path_, "write failed: " + reason(errno));
        if (direct_) return;
        if (::rename(tmp_.c_str(), target_.c_str()) != 0)
            throw OutputError(path_, "cannot rename the temporary file into place: " + reason(errno));
        tmp_.clear();
    }

private:
    std::string path_, target_, tmp_;
    int fd_ = -1;
    bool direct_ = false;
};

void check_writable(const std::string& path, const Mesh& mesh, const FaceAttributes& faces) {
    if (mesh.positions.size() % 3 != 0 || mesh.triangles.size() % 3 != 0)
        throw OutputError(path, "cannot write: positions or triangles array length is not a multiple of 3");
    std::size_t nv = mesh.num_vertices(), nt = mesh.num_triangles();
    if (nv >= kInvalid) throw OutputError(path, "cannot write: too many vertices for 32-bit indices");
    for (std::size_t i = 0; i < mesh.triangles.size(); ++i)
        if (mesh.triangles[i] >= nv)
            throw OutputError(path, "cannot write: triangle " + std::to_string(i / 3) + " refers to vertex " +
                                        std::to_string(mesh.triangles[i]) + " of " + std::to_string(nv));
    if (!faces.cluster.empty() && faces.cluster.size() != nt)
        throw OutputError(path, "cannot write: " + std::to_string(faces.cluster.size()) +
                                    " cluster ids for " + std::to_string(nt) + " triangles");
    if (!faces.rgb.empty() && faces.rgb.size() != 3 * nt)
        throw OutputError(path, "cannot write: " + std::to_string(faces.rgb.size()) + " colour bytes for " +
                                    std::to_string(nt) + " triangles");
}

}  // namespace

void write_mesh(const std::string& path, const Mesh& mesh, const WriteOptions& options,
                const FaceAttributes& faces) {
    Format format;
    try {
        format = format_from_path(path);
    } catch (const InputError& e) {
        throw OutputError(path, e.message());
    }
    check_writable(path, mesh, faces);
    if (format == Format::stl && mesh.num_triangles() > 0xffffffffu)
        throw OutputError(path, "cannot write: binary STL holds at most 2^32-1 triangles");
    OutputFile file(path);
    FdSink fd_sink(file.fd(), path);
    std::unique_ptr<GzipSink> gz;
    if (detail::has_gz_extension(path)) gz = std::make_unique<GzipSink>(fd_sink, path);
    detail::Sink& sink = gz ? static_cast<detail::Sink&>(*gz) : fd_sink;
    {
        detail::OutBuffer out(sink);
        try {
            switch (format) {
                case Format::ply:
                    detail::write_ply(out, mesh, options.ascii, faces);
                    break;
                case Format::obj:
                    detail::write_obj(out, mesh);
                    break;
                case Format::off:
                    detail::write_off(out, mesh);
                    break;
                case Format::stl:
                    detail::write_stl(out, mesh, options.ascii);
                    break;
            }
        } catch (const std::bad_alloc&) {
            throw OutputError(path, "out of memory");
        }
        out.flush();
    }
    sink.finish();
    file.commit();
}

}  // namespace meshcvd
