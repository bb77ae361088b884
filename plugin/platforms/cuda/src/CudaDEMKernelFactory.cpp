/*
 * CUDA kernels of the vibro-openmm plugin: registers the common DEM kernels
 * (plugin/platforms/common: DEMContactForce, DEMAdamsIntegrator) on OpenMM's CUDA platform.
 */

#include "CommonDEMAdamsKernels.h"
#include "CommonDEMKernels.h"
#include "openmm/KernelFactory.h"
#include "openmm/OpenMMException.h"
#include "openmm/internal/ContextImpl.h"
#include "openmm/internal/windowsExport.h"
#include "openmm/cuda/CudaContext.h"
#include "openmm/cuda/CudaPlatform.h"

using namespace VibroOpenMM;
using namespace OpenMM;
using namespace std;

namespace {

/** Creates the DEM kernels on a CUDA context. */
class CudaDEMKernelFactory : public KernelFactory {
public:
    KernelImpl* createKernelImpl(string name, const Platform& platform, ContextImpl& context) const {
        CudaPlatform::PlatformData& data = *static_cast<CudaPlatform::PlatformData*>(context.getPlatformData());
        if (data.contexts.size() != 1)
            throw OpenMMException("The vibro-openmm plugin supports one CUDA device per Context; set the "
                                  "DeviceIndex property to a single device");
        if (name == CalcDEMContactForceKernel::Name())
            return new CommonCalcDEMContactForceKernel(name, platform, *data.contexts[0]);
        if (name == IntegrateDEMAdamsStepKernel::Name())
            return new CommonIntegrateDEMAdamsStepKernel(name, platform, *data.contexts[0]);
        throw OpenMMException("CudaDEMKernelFactory: no kernel named " + name);
    }
};

} // namespace

extern "C" OPENMM_EXPORT void registerPlatforms() {
}

extern "C" OPENMM_EXPORT void registerKernelFactories() {
    try {
        Platform& platform = Platform::getPlatformByName("CUDA");
        platform.registerKernelFactory(CalcDEMContactForceKernel::Name(), new CudaDEMKernelFactory());
        platform.registerKernelFactory(IntegrateDEMAdamsStepKernel::Name(), new CudaDEMKernelFactory());
    }
    catch (const std::exception&) {
        // The CUDA platform is not available (no driver or GPU): nothing to register.
    }
}
