// Numerical failures inside ViSP's dependencies become C++ exceptions instead of aborting the process.
//
// ViSP computes some SVDs with GSL, whose default error handler calls abort() (e.g. "SVD decomposition failed to
// converge" on points of magnitude 1e100). vsp replaces that handler, once, by one that records the failure for the
// calling thread and returns (GSL then returns an error code, which ViSP ignores); every native entry point that
// reaches ViSP's linear algebra opens a NumericGuard and calls check() after the computation, which throws
// std::runtime_error naming the failure. Results computed after such a failure are discarded.
#pragma once

#include <string>

namespace vsp {

// Installs vsp's GSL error handler (idempotent; a no-op when vsp is built without GSL headers).
void install_numeric_error_handler();

class NumericGuard
{
public:
  NumericGuard();  // clears this thread's recorded failure
  // Throws std::runtime_error("<what> failed: <the library's message>") when a failure was recorded since.
  void check(const char *what) const;
};

} // namespace vsp
