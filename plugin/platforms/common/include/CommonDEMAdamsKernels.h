#ifndef VIBRO_OPENMM_COMMON_DEM_ADAMS_KERNELS_H_
#define VIBRO_OPENMM_COMMON_DEM_ADAMS_KERNELS_H_

/*
 * The CUDA/OpenCL implementation of IntegrateDEMAdamsStepKernel, written once against OpenMM's
 * common compute framework (ComputeContext); plugin/platforms/cuda and plugin/platforms/opencl only
 * create it with their context. Design: docs/native.md, docs/gpu.md.
 */

#include "VibroOpenMMKernels.h"
#include "openmm/common/ComputeArray.h"
#include "openmm/common/ComputeContext.h"
#include "openmm/common/ComputeKernel.h"
#include "openmm/common/ComputeVectorTypes.h"
#include <string>
#include <vector>

namespace VibroOpenMM {

/**
 * The ABM4 step of a DEMAdamsIntegrator on a ComputeContext, in the context's `mixed` precision
 * (positions with the mixed-precision correction, velocities and the Adams history in double for
 * mixed and double precision). One kernel launch between consecutive force evaluations: start-up:
 * history push + half step, full step; PECE: (history push +) predictor (state save, kinematic
 * boundary DOFs), corrector; PEC: (previous corrector, writing its evaluation into the history, +)
 * predictor. What the step's last evaluation owes (the PECE push, the PEC corrector) is carried
 * into the next step's predictor launch within one DEMAdamsIntegrator::step call, and in
 * finishSteps() (or at once where the context reorders atoms in between) done by that launch
 * without its prediction, so that the state between calls is always complete.
 * The boundary motion laws are evaluated on the device at the stage time (double where the device
 * has it). Per-atom arrays are in the context's atom order and are permuted by a ReorderListener
 * when the context reorders atoms (the kernel calls ComputeContext::reorderAtoms after each step,
 * as OpenMM's integrators do); the permutation runs on the device, from an uploaded map of old
 * indices.
 */
class CommonIntegrateDEMAdamsStepKernel : public IntegrateDEMAdamsStepKernel {
public:
    CommonIntegrateDEMAdamsStepKernel(std::string name, const OpenMM::Platform& platform, OpenMM::ComputeContext& cc);
    void initialize(const OpenMM::System& system, const DEMAdamsIntegrator& integrator);
    void execute(OpenMM::ContextImpl& context, const DEMAdamsIntegrator& integrator);
    void finishSteps(OpenMM::ContextImpl& context);
    double computeKineticEnergy(OpenMM::ContextImpl& context, const DEMAdamsIntegrator& integrator);
    long long getStepCount() const {
        return nstep;
    }
    void setStepCount(long long steps) {
        nstep = steps;
    }
    double getTime() const {
        return time;
    }
    void setTime(double time) {
        this->time = time;
    }
    void getPerDofValues(OpenMM::ContextImpl& context, const std::string& name, std::vector<double>& values);
    void setPerDofValues(OpenMM::ContextImpl& context, const std::string& name, const std::vector<double>& values);
    void createCheckpoint(OpenMM::ContextImpl& context, std::ostream& stream);
    void loadCheckpoint(OpenMM::ContextImpl& context, std::istream& stream);
private:
    class ReorderListener;
    void createKernels();
    /** Upload the constant per-atom data (masses, drag, body frames) in the current atom order. */
    void uploadParticleData();
    /** Permute every per-atom array from the order lastOrder into the context's current one. */
    void permuteToAtomOrder();
    /** Download the history ring and phi into System-order host arrays (9 arrays of 3 per particle). */
    void downloadState(const std::vector<int>& order, std::vector<std::vector<double> >& state);
    /** Upload System-order state arrays (see downloadState) in the given atom order. */
    void uploadState(const std::vector<int>& order, const std::vector<std::vector<double> >& state);
    /** Set the body angle parameters at the stage time ts. */
    void setAngleParameters(OpenMM::ContextImpl& context, double ts);
    void evaluate(OpenMM::ContextImpl& context);
    /** Kernel arguments of the `mixed` type, and of the motion-law type (double where supported). */
    void addMixedArg(OpenMM::ComputeKernel& kernel, double value);
    void setMixedArg(OpenMM::ComputeKernel& kernel, int index, double value);
    void setLawArg(OpenMM::ComputeKernel& kernel, int index, double ts);
    /**
     * The predictor launch at stage time ts: first what the last evaluation still owes (the
     * pending corrector or history push), then the prediction if predict.
     */
    void launchPredictor(double ts, bool predict);
    /** Do the pending corrector or push: the predictor launch without its prediction. */
    void completePending();
    /**
     * Renumber the atoms along a Hilbert curve over their bounding box (docs/gpu.md, "Atom
     * order"): the context's arrays are permuted and the reorder listeners run, as for OpenMM's
     * own reordering, which a System of DEM contact forces alone never gets. Every sortInterval
     * steps where the System has no other force, no constraint and no virtual site.
     */
    void sortAtomsSpatially();
    template <class Real4, class Mixed4>
    void sortAtomsSpatially(bool correction);
    void startupStep(OpenMM::ContextImpl& context, double t);
    void adamsStep(OpenMM::ContextImpl& context, double t);
    OpenMM::ComputeContext& cc;
    bool pec, rotation, useDouble;
    /**
     * What the last evaluation still owes, done by the next predictor launch or completePending():
     * the history push (PECE, W_3) or the corrector (PEC).
     */
    bool pendingPush, pendingCorrect;
    int numParticles, numHarmonics, numRotations, lawStride, groups, head;
    double dt, t0, time, gravityX, gravityY;
    long long nstep;
    /** Steps between spatial sorts of the atoms where VIBRO_DEM_SORT_INTERVAL is unset. */
    static const int DefaultSortInterval = 10000;
    // steps between spatial sorts of the atoms (0: never), steps since the last sort or reordering
    int sortInterval, stepsSinceSort;
    std::string sampleParameter;
    std::vector<DEMAdamsIntegrator::Body> bodies;
    // Per particle, System order: (mass, z mass, linear drag, angular drag), (X - c, c), body.
    std::vector<OpenMM::mm_double4> dofData, kinData;
    std::vector<int> bodyData;
    /** x and y of phi per particle, System order: set through setPerDofValues or checkpoints, no step changes them. */
    std::vector<double> phiXY;
    std::vector<int> lastOrder;
    OpenMM::ComputeArray dofInfo, kinInfo, bodyOf, laws, lawCounts, history, phi, xk, vk;
    OpenMM::ComputeArray scratch, scratchInt, permuteMap;
    OpenMM::ComputeKernel halfKernel, fullKernel, predictKernel, correctKernel;
    OpenMM::ComputeKernel gatherKernel, copyBackKernel, gather2Kernel, copyBack2Kernel, gather1Kernel, copyBack1Kernel;
    OpenMM::ComputeKernel gatherIntKernel, copyBackIntKernel;
};

} // namespace VibroOpenMM

#endif // VIBRO_OPENMM_COMMON_DEM_ADAMS_KERNELS_H_
