/*
 * OpenCL kernels of the vibro-openmm plugin: registers the common DEM kernels
 * (plugin/platforms/common: DEMContactForce, DEMAdamsIntegrator) on OpenMM's OpenCL platform.
 */

#include "CommonDEMAdamsKernels.h"
#include "CommonDEMKernels.h"
#include "openmm/KernelFactory.h"
#include "openmm/OpenMMException.h"
#include "openmm/internal/ContextImpl.h"
#include "openmm/internal/windowsExport.h"
#include "openmm/opencl/OpenCLContext.h"
#include "openmm/opencl/OpenCLPlatform.h"

using namespace VibroOpenMM;
using namespace OpenMM;
using namespace std;

namespace {

/** Creates the DEM kernels on an OpenCL context. */
class OpenCLDEMKernelFactory : public KernelFactory {
public:
    KernelImpl* createKernelImpl(string name, const Platform& platform, ContextImpl& context) const {
        OpenCLPlatform::PlatformData& data = *static_cast<OpenCLPlatform::PlatformData*>(context.getPlatformData());
        if (data.contexts.size() != 1)
            throw OpenMMException("The vibro-openmm plugin supports one OpenCL device per Context; set the "
                                  "DeviceIndex property to a single device");
        if (name == CalcDEMContactForceKernel::Name())
            return new CommonCalcDEMContactForceKernel(name, platform, *data.contexts[0]);
        if (name == IntegrateDEMAdamsStepKernel::Name())
            return new CommonIntegrateDEMAdamsStepKernel(name, platform, *data.contexts[0]);
        throw OpenMMException("OpenCLDEMKernelFactory: no kernel named " + name);
    }
};

} // namespace

extern "C" OPENMM_EXPORT void registerPlatforms() {
}

extern "C" OPENMM_EXPORT void registerKernelFactories() {
    try {
        Platform& platform = Platform::getPlatformByName("OpenCL");
        platform.registerKernelFactory(CalcDEMContactForceKernel::Name(), new OpenCLDEMKernelFactory());
        platform.registerKernelFactory(IntegrateDEMAdamsStepKernel::Name(), new OpenCLDEMKernelFactory());
    }
    catch (const std::exception&) {
        // The OpenCL platform is not available (no OpenCL runtime): nothing to register.
    }
}
