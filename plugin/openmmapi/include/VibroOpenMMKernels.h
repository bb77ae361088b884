#ifndef VIBRO_OPENMM_KERNELS_H_
#define VIBRO_OPENMM_KERNELS_H_

/*
 * Abstract kernels of the vibro-openmm plugin. Each platform (Reference/CPU in
 * plugin/platforms/reference, CUDA and OpenCL through plugin/platforms/common) implements them.
 */

#include "DEMAdamsIntegrator.h"
#include "DEMContactForce.h"
#include "openmm/KernelImpl.h"
#include "openmm/Platform.h"
#include "openmm/System.h"
#include "openmm/internal/ContextImpl.h"
#include <iosfwd>
#include <string>
#include <vector>

namespace VibroOpenMM {

/**
 * Compute the forces, z torques and elastic energy of a DEMContactForce, and record its boundary
 * contact events.
 *
 * Contract for implementations (docs/model.md sections 2-5 and 7, DEMContactForce.h):
 * - execute() adds the contact forces (x, y) and torques (z force) to the context's forces and
 *   returns the elastic energy (only when includeEnergy). It reads positions and velocities
 *   (z velocity = omega) from the context, and the global parameters
 *   DEMContactForce::sampleTimeParameter() and DEMContactForce::bodyAngleParameter(k) of the
 *   rotating bodies.
 * - Events: execute() takes a sample when the sample-time parameter differs from its value at the
 *   previous sample, whether or not includeForces is set; the open-contact state and the buffer of
 *   finished events live with the kernel (on the device for GPU platforms) and are only copied to the
 *   host by getEvents() / getContactState(). Events in the buffer are ordered by (boundary particle,
 *   medium particle) within one sample, samples in time order.
 * - All indices crossing this interface (events, contact state) are System particle indices, whatever
 *   order the platform keeps its atoms in.
 * - Overlap record: execute() with includeForces folds the largest overlap fraction of its contacts
 *   into the record's element for the context's step count (ContextImpl::getStepCount) less the
 *   record's origin, by a maximum; the record lives with the kernel (on the device for GPU
 *   platforms) and is only copied to the host by getStepMaxOverlapFractions().
 */
class CalcDEMContactForceKernel : public OpenMM::KernelImpl {
public:
    static std::string Name() {
        return "CalcDEMContactForce";
    }
    CalcDEMContactForceKernel(std::string name, const OpenMM::Platform& platform)
        : OpenMM::KernelImpl(name, platform) {
    }
    /**
     * Initialize the kernel.
     *
     * @param system  the System this kernel will be applied to (masses are read from it)
     * @param force   the DEMContactForce this kernel will be used for
     */
    virtual void initialize(const OpenMM::System& system, const DEMContactForce& force) = 0;
    /**
     * Execute the kernel: add forces and torques, take an event sample when due.
     *
     * @param context        the context in which to execute this kernel
     * @param includeForces  true if forces should be computed
     * @param includeEnergy  true if the energy should be computed
     * @return the elastic energy (mJ) if includeEnergy, else 0
     */
    virtual double execute(OpenMM::ContextImpl& context, bool includeForces, bool includeEnergy) = 0;
    /**
     * Copy changed per-particle data, laws, type-pair parameters and cutoff to the context.
     */
    virtual void copyParametersToContext(OpenMM::ContextImpl& context, const DEMContactForce& force) = 0;
    /**
     * Move the finished events into events (appended, DEMContactForce::NumEventFields doubles each,
     * EVENT_DTYPE order) and clear the kernel's buffer.
     */
    virtual void drainEvents(OpenMM::ContextImpl& context, std::vector<double>& events) = 0;
    /** Get the open-contact state (layout: DEMContactForce::getContactState). */
    virtual void getContactState(OpenMM::ContextImpl& context, std::vector<double>& state) = 0;
    /** Replace the open-contact state (layout: DEMContactForce::getContactState). */
    virtual void setContactState(OpenMM::ContextImpl& context, const std::vector<double>& state) = 0;
    /**
     * Move the overlap record into fractions (replaced) and clear it; the step count of the context
     * now becomes the record's origin (layout: DEMContactForce::getStepMaxOverlapFractions).
     */
    virtual void getStepMaxOverlapFractions(OpenMM::ContextImpl& context, std::vector<double>& fractions) = 0;
};

/**
 * Take steps of a DEMAdamsIntegrator (docs/native.md): the start-up, predictor, corrector and history
 * shift, the kinematic boundary DOFs, the sample-time and body-angle parameters.
 *
 * Contract: execute() takes exactly the stages of the CustomIntegrator of
 * vibro_openmm/engine/integrators.py (scheme abm4_pece / abm4_pec) and evaluates the forces through
 * ContextImpl::calcForcesAndEnergy at the same states, then advances the context's step count by one
 * (as OpenMM's integrators do; DEMContactForce's overlap record counts steps by it). The Adams
 * history and the accumulated angles live with the kernel, indexed like the System's particles
 * wherever the platform keeps its atoms, and go into checkpoints.
 */
class IntegrateDEMAdamsStepKernel : public OpenMM::KernelImpl {
public:
    static std::string Name() {
        return "IntegrateDEMAdamsStep";
    }
    IntegrateDEMAdamsStepKernel(std::string name, const OpenMM::Platform& platform)
        : OpenMM::KernelImpl(name, platform) {
    }
    /** Initialize the kernel for a System and the integrator's particle and body data. */
    virtual void initialize(const OpenMM::System& system, const DEMAdamsIntegrator& integrator) = 0;
    /** Take one step. */
    virtual void execute(OpenMM::ContextImpl& context, const DEMAdamsIntegrator& integrator) = 0;
    /**
     * Called by DEMAdamsIntegrator::step after its last step: a kernel that carries work over into
     * the next step of the same call (the GPU kernels' PECE history push, fused into the next
     * predictor) completes it here, so that the state between calls is complete. Default: nothing.
     */
    virtual void finishSteps(OpenMM::ContextImpl& context) {
    }
    /** Kinetic energy of the media, 1/2 m v^2 + 1/2 I omega^2 (mJ). */
    virtual double computeKineticEnergy(OpenMM::ContextImpl& context, const DEMAdamsIntegrator& integrator) = 0;
    /** Steps taken since the start. */
    virtual long long getStepCount() const = 0;
    virtual void setStepCount(long long steps) = 0;
    /** Time of the current state (ms). */
    virtual double getTime() const = 0;
    virtual void setTime(double time) = 0;
    /**
     * Get a per-DOF state array (3 values per particle, System order): "phi" (accumulated angles on
     * z, rad), "a0".."a3" (accelerations) or "u0".."u3" (rates) of the Adams history, newest first.
     */
    virtual void getPerDofValues(OpenMM::ContextImpl& context, const std::string& name, std::vector<double>& values) = 0;
    /** Set a per-DOF state array (see getPerDofValues). */
    virtual void setPerDofValues(OpenMM::ContextImpl& context, const std::string& name, const std::vector<double>& values) = 0;
    /** Write the step count, the Adams history and the angles. */
    virtual void createCheckpoint(OpenMM::ContextImpl& context, std::ostream& stream) = 0;
    /** Read what createCheckpoint() wrote. */
    virtual void loadCheckpoint(OpenMM::ContextImpl& context, std::istream& stream) = 0;
};

} // namespace VibroOpenMM

#endif // VIBRO_OPENMM_KERNELS_H_
