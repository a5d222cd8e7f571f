#pragma once
#include <functional>

namespace meshcvd {
/// Progress callback: stage name ("read", "cluster", ...) and fraction done in [0, 1].
/// The library never prints; the CLI renders these on a terminal. May be empty.
using ProgressFn = std::function<void(const char* stage, double fraction)>;
}  // namespace meshcvd
