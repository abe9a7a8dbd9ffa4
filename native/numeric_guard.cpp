#include "numeric_guard.hpp"

#include <stdexcept>

#include <visp3/core/vpConfig.h>

// Only when ViSP itself is built on GSL (Debian 12's 3.5 is): then libgsl is loaded with ViSP and its default error
// handler would abort() the process. A ViSP without GSL (other LAPACK back-ends) needs no handler.
#if defined(VISP_HAVE_GSL) && __has_include(<gsl/gsl_errno.h>)
#include <gsl/gsl_errno.h>
#define VSP_HAVE_GSL_HEADERS 1
#endif

namespace vsp {

namespace {

thread_local std::string t_failure;

#ifdef VSP_HAVE_GSL_HEADERS
void record_gsl_error(const char *reason, const char *file, int line, int gsl_errno)
{
  if (t_failure.empty()) {
    t_failure = std::string("GSL: ") + (reason ? reason : "error") + " (" + gsl_strerror(gsl_errno) + ", " +
                (file ? file : "?") + ":" + std::to_string(line) + ")";
  }
}
#endif

} // namespace

void install_numeric_error_handler()
{
#ifdef VSP_HAVE_GSL_HEADERS
  gsl_set_error_handler(&record_gsl_error);
#endif
}

NumericGuard::NumericGuard() { t_failure.clear(); }

void NumericGuard::check(const char *what) const
{
  if (!t_failure.empty()) {
    const std::string message = std::string(what) + " failed: " + t_failure;
    t_failure.clear();
    throw std::runtime_error(message);
  }
}

} // namespace vsp
