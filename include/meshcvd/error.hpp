#pragma once
// Errors at the public boundary. Each carries the file it concerns (may be empty for in-memory
// meshes) and, where known, a position ("line 12", "byte 4096", "triangle 7"), so the CLI can print
// one line: "meshcvd: error: FILE: what is wrong, and where".

#include <stdexcept>
#include <string>

namespace meshcvd {

class Error : public std::runtime_error {
public:
    Error(std::string file, std::string message, std::string position = {})
        : std::runtime_error(compose(file, message, position)),
          file_(std::move(file)),
          message_(std::move(message)),
          position_(std::move(position)) {}

    const std::string& file() const { return file_; }
    const std::string& message() const { return message_; }
    const std::string& position() const { return position_; }

private:
    static std::string compose(const std::string& f, const std::string& m, const std::string& p) {
        std::string s;
        if (!f.empty()) s += f + ": ";
        s += m;
        if (!p.empty()) s += " (at " + p + ")";
        return s;
    }
    std::string file_, message_, position_;
};

/// The input file or mesh is unreadable, malformed or unusable (NaN, bad index, no triangles...).
class InputError : public Error {
    using Error::Error;
};
/// The output could not be written (folder missing, permission, disk full...).
class OutputError : public Error {
    using Error::Error;
};
/// The request cannot be met for this input (impossible N, memory limit...).
class JobError : public Error {
    using Error::Error;
};

}  // namespace meshcvd
