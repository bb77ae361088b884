#ifndef VIBRO_OPENMM_REFERENCE_DEM_ADAMS_KERNELS_H_
#define VIBRO_OPENMM_REFERENCE_DEM_ADAMS_KERNELS_H_

#include "VibroOpenMMKernels.h"
#include "ReferenceDEMThreads.h"
#include "openmm/internal/ForceImpl.h"
#include <functional>
#include <memory>
#include <string>
#include <vector>

namespace VibroOpenMM {

/**
 * Reference/CPU implementation of IntegrateDEMAdamsStepKernel, in double precision.
 *
 * Every per-DOF update evaluates the same arithmetic, in the same order, as the CustomIntegrator's
 * expressions (vibro_openmm/engine/integrators.py), so the two agree to the last bit on the same
 * forces. The per-DOF loops are split among the members of the Context's DEMThreadTeam by contiguous
 * particle ranges (1 on the Reference platform, the CPU platform's thread count on CPU); each DOF is
 * updated by one thread, so results do not depend on the thread count. The Reference and CPU
 * platforms keep atoms in System order: the history arrays are indexed by System particle.
 *
 * Where the integration force groups hold DEMContactForces only (fused mode), the forces are
 * evaluated by calling their ForceImpls directly on forces zeroed in the preceding per-DOF pass,
 * which gives the same forces as ContextImpl::calcForcesAndEnergy without the platform's own
 * per-evaluation passes (the CPU platform's single-precision copies and force buffers). A PECE
 * step's history push (the acceleration of the corrected state) runs in the next step's predictor
 * pass, or in finishSteps after the last step of a call.
 */
class ReferenceIntegrateDEMAdamsStepKernel : public IntegrateDEMAdamsStepKernel {
public:
    /**
     * @param team  the Context's thread team (NULL: compute in the calling thread)
     */
    ReferenceIntegrateDEMAdamsStepKernel(std::string name, const OpenMM::Platform& platform, std::shared_ptr<DEMThreadTeam> team);
    void initialize(const OpenMM::System& system, const DEMAdamsIntegrator& integrator);
    void execute(OpenMM::ContextImpl& context, const DEMAdamsIntegrator& integrator);
    /** Push the history that the last PECE step left to the next step's predictor pass. */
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
    /** Motion-law state of one body at a stage time. */
    struct BodyState {
        double cosTheta, sinTheta, omega, dx, dy, ux, uy;
    };
    /** Run f(begin, end) over contiguous particle ranges, one per thread. */
    void parallel(const std::function<void(int, int)>& f);
    /** Set the stage time: body angle parameters, kinematic positions kx and velocities kv. */
    void stageTime(OpenMM::ContextImpl& context, double ts);
    /**
     * Evaluate the forces of the integration groups at the context's current state; zeroed: the
     * caller has set the forces to zero (the direct evaluation needs that).
     */
    void evaluate(OpenMM::ContextImpl& context, bool zeroed);
    /** Whether the forces are evaluated directly (see the class comment); set by the first step. */
    bool directEvaluation(OpenMM::ContextImpl& context);
    /**
     * Shift the history and put (rate, acceleration) in front: from the forces and velocities if
     * accel is NULL, else swapped in from accel and rate (which then hold scratch values).
     */
    void pushHistory(OpenMM::ContextImpl& context, std::vector<double>* accel, std::vector<double>* rate);
    /** The corrector over all particles (ap, up from the forces; x, phi, v); zero: then zero the forces. */
    void correctPass(OpenMM::ContextImpl& context, bool zero);
    /** The corrector formulas of the media DOFs [begin, end) (correctMedia). */
    void correctRun(int begin, int end, bool zero, double* x, double* v, double* force);
    /** The corrector formulas of the 3 DOFs of boundary pseudo-particle i. */
    void correctBoundary(OpenMM::ContextImpl& context, int i, bool zero);
    /** acc = (f + m (g - c v)) / m at the context's current forces and velocities, and rate = v. */
    void acceleration(OpenMM::ContextImpl& context, std::vector<double>& acc, std::vector<double>* rate);
    void saveState(OpenMM::ContextImpl& context);
    void startupStep(OpenMM::ContextImpl& context, double t);
    void adamsStep(OpenMM::ContextImpl& context, double t);
    /** The per-DOF state array of an index (DEMAdamsIntegratorUtilities::getPerDofIndex). */
    std::vector<double>& perDof(int index);
    int numParticles, numThreads, numHarmonics, numRotations;
    bool pec, moving;
    double dt, t0, time;
    int groups;
    long long nstep;
    std::string sampleParameter;
    std::vector<DEMAdamsIntegrator::Body> bodies;
    std::vector<BodyState> bodyState;
    std::vector<int> body, boundaryParticles;
    std::vector<char> isBoundary;
    std::vector<int> runEnd; // end of the run of consecutive media (or of the one boundary particle) of i
    int direct; // -1 not known yet, 0 through ContextImpl::calcForcesAndEnergy, 1 directly
    bool pendingHistory; // a PECE step's history push is left to the next predictor pass
    bool pendingCorrect; // a PEC step's corrector is left to the next predictor pass
    std::vector<OpenMM::ForceImpl*> directForces;
    // constant per-DOF data (3 per particle)
    std::vector<double> tmask, rmask, kmask, mi, gv, cd, kc, kp, kq;
    // state per DOF
    std::vector<double> kx, kv, xk, vk, phik, phi, ap, up;
    std::vector<double> a[4], u[4];
    std::shared_ptr<DEMThreadTeam> team;
};

} // namespace VibroOpenMM

#endif // VIBRO_OPENMM_REFERENCE_DEM_ADAMS_KERNELS_H_
