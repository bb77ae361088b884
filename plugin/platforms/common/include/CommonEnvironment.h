#ifndef VIBRO_OPENMM_COMMON_ENVIRONMENT_H_
#define VIBRO_OPENMM_COMMON_ENVIRONMENT_H_

/* Tuning knobs of the common (CUDA/OpenCL) kernels read from the environment. */

#include "openmm/OpenMMException.h"
#include <cstdlib>
#include <string>

namespace VibroOpenMM {

/**
 * The integer value of the environment variable name (lo .. hi), or fallback where it is unset;
 * owner names the class in the error for a bad value, unset explains the fallback.
 */
inline int integerFromEnvironment(const char* owner, const char* name, int lo, int hi, int fallback,
                                  const std::string& unset) {
    const char* value = std::getenv(name);
    if (value == NULL)
        return fallback;
    char* end = NULL;
    const long requested = std::strtol(value, &end, 10);
    if (end == value || *end != '\0' || requested < lo || requested > hi)
        throw OpenMM::OpenMMException(std::string(owner) + ": " + name + " is '" + value + "'; it must be an integer from " +
                                      std::to_string(lo) + " to " + std::to_string(hi) + " (unset: " + unset + ")");
    return (int) requested;
}

} // namespace VibroOpenMM

#endif
