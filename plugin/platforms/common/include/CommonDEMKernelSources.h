#ifndef VIBRO_OPENMM_COMMON_DEM_KERNEL_SOURCES_H_
#define VIBRO_OPENMM_COMMON_DEM_KERNEL_SOURCES_H_

#include <string>

namespace VibroOpenMM {

/**
 * Source of the common CUDA/OpenCL kernels (src/kernels/*.cc), embedded at build time by
 * plugin/platforms/common/CMakeLists.txt.
 */
class CommonDEMKernelSources {
public:
    /** openmmapi/include/internal/DEMContactLaws.h, for the device (dem_real = mixed): the contact laws. */
    static const std::string demContactLaws;
    /** src/kernels/demContact.cc: pair forces, torques and event sampling (after demContactLaws). */
    static const std::string demContact;
    /** src/kernels/demAdams.cc: the stages of the DEMAdamsIntegrator step. */
    static const std::string demAdams;
};

} // namespace VibroOpenMM

#endif // VIBRO_OPENMM_COMMON_DEM_KERNEL_SOURCES_H_
