#ifndef VIBRO_OPENMM_DEM_ADAMS_INTEGRATOR_UTILITIES_H_
#define VIBRO_OPENMM_DEM_ADAMS_INTEGRATOR_UTILITIES_H_

#include "DEMAdamsIntegrator.h"
#include "internal/windowsExportVibro.h"
#include <istream>
#include <ostream>
#include <string>
#include <vector>

namespace VibroOpenMM {

/**
 * The platform-independent part of the DEMAdamsIntegrator kernels (Reference/CPU and the common
 * CUDA/OpenCL kernel), as OpenMM's CustomIntegratorUtilities serves its CustomIntegrator kernels:
 * the bodies' motion laws read into plain arrays, a body's rotation at a stage time, the names of
 * the per-DOF state and the checkpoint layout. Units: mm, ms; rad, rad/ms.
 */
class OPENMM_EXPORT_VIBRO DEMAdamsIntegratorUtilities {
public:
    /** The per-DOF state arrays: a0..a3, u0..u3, phi (3 values per particle each). */
    static const int NumPerDofArrays = 9;
    /**
     * Read the bodies of an integrator (in body index order) and the largest numbers of translation
     * and rotation harmonics of any one body.
     *
     * @param integrator    the integrator
     * @param bodies        set to its bodies: centres, harmonics, angle parameter names
     * @param numHarmonics  set to the most translation harmonics of a body
     * @param numRotations  set to the most rotation harmonics of a body
     */
    static void getBodies(const DEMAdamsIntegrator& integrator, std::vector<DEMAdamsIntegrator::Body>& bodies,
                          int& numHarmonics, int& numRotations);
    /**
     * The ramp factor of a body's harmonics at time t and its time derivative: ramp > 0:
     * tau = min(max(t / ramp, 0), 1), s = tau*tau*tau*(10 + tau*(-15 + tau*6)) and
     * s' = 30*q*q/ramp, q = tau*(1 - tau) (1/ms); ramp = 0: s = 1, s' = 0. The same operations as
     * vibro_openmm.motion.ramp_factor, the CustomIntegrator and the common kernel.
     */
    static void computeRamp(double ramp, double t, double& s, double& ds);
    /**
     * The rotation of a body at time ts: theta(ts) - theta(0) and theta'(ts), summed harmonic by
     * harmonic in the CustomIntegrator's order (a body without rotation harmonics: 0 and 0); with
     * the ramp factor s of the body, term r is s*(a*sin(w ts + p)) - theta0 and its rate
     * s'*(a*sin(w ts + p)) + s*(a*w*cos(w ts + p)).
     *
     * @param body   the body
     * @param ts     the stage time (ms)
     * @param theta  set to the angle (rad)
     * @param omega  set to the angular velocity (rad/ms)
     */
    static void computeRotation(const DEMAdamsIntegrator::Body& body, double ts, double& theta, double& omega);
    /**
     * The index of a per-DOF state name (DEMAdamsIntegrator::getPerDofValues): a0..a3 -> 0..3,
     * u0..u3 -> 4..7, phi -> 8. Throws an OpenMMException naming the valid names for any other.
     */
    static int getPerDofIndex(const std::string& name);
    /**
     * Write the kernels' checkpoint (the same on every platform): the step count, the time (ms),
     * then a0, u0, a1, u1, a2, u2, a3, u3 and phi, 3 doubles per particle each in System order.
     *
     * @param state  state[k]: the array of per-DOF index k (getPerDofIndex)
     */
    static void writeCheckpoint(std::ostream& stream, long long nstep, double time,
                                const std::vector<double>* const state[NumPerDofArrays]);
    /**
     * Read a checkpoint written by writeCheckpoint into the step count, the time and the arrays
     * state[k] (already of 3 values per particle). Throws an OpenMMException where the stream ends
     * early (a truncated checkpoint, or one of another system).
     */
    static void readCheckpoint(std::istream& stream, long long& nstep, double& time,
                               std::vector<double>* const state[NumPerDofArrays]);
};

} // namespace VibroOpenMM

#endif // VIBRO_OPENMM_DEM_ADAMS_INTEGRATOR_UTILITIES_H_
