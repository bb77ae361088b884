#include "ReferenceDEMAdamsKernels.h"
#include "ReferenceDEMKernels.h"
#include "ReferenceDEMThreads.h"
#include "openmm/KernelFactory.h"
#include "openmm/OpenMMException.h"
#include "openmm/internal/ContextImpl.h"
#include "openmm/internal/windowsExport.h"
#include "openmm/reference/ReferencePlatform.h"
#include <memory>
#include <string>

using namespace VibroOpenMM;
using namespace OpenMM;
using namespace std;

namespace {

/** Creates the Reference/CPU kernels of the plugin. */
class ReferenceDEMKernelFactory : public KernelFactory {
public:
    KernelImpl* createKernelImpl(string name, const Platform& platform, ContextImpl& context) const {
        if (name == CalcDEMContactForceKernel::Name())
            return new ReferenceCalcDEMContactForceKernel(name, platform, team(platform, context));
        if (name == IntegrateDEMAdamsStepKernel::Name())
            return new ReferenceIntegrateDEMAdamsStepKernel(name, platform, team(platform, context));
        throw OpenMMException("ReferenceDEMKernelFactory: no kernel named " + name);
    }
private:
    /**
     * The Context's thread team, shared by its kernels, of the CPU platform's thread count (its
     * "Threads" property); none (one thread) on the Reference platform or with one thread.
     */
    static shared_ptr<DEMThreadTeam> team(const Platform& platform, ContextImpl& context) {
        if (platform.getName() != "CPU")
            return nullptr;
        int threads = 0;
        try {
            threads = stoi(platform.getPropertyValue(context.getOwner(), "Threads"));
        }
        catch (const std::exception&) {
            threads = 0;
        }
        if (threads == 1)
            return nullptr;
        return DEMThreadTeam::sharedTeam(context, threads);
    }
};

} // namespace

extern "C" OPENMM_EXPORT void registerPlatforms() {
}

extern "C" OPENMM_EXPORT void registerKernelFactories() {
    // Every platform derived from ReferencePlatform (Reference and CPU) gets the Reference kernels.
    for (int i = 0; i < Platform::getNumPlatforms(); i++) {
        Platform& platform = Platform::getPlatform(i);
        if (dynamic_cast<ReferencePlatform*>(&platform) != NULL) {
            platform.registerKernelFactory(CalcDEMContactForceKernel::Name(), new ReferenceDEMKernelFactory());
            platform.registerKernelFactory(IntegrateDEMAdamsStepKernel::Name(), new ReferenceDEMKernelFactory());
        }
    }
}
