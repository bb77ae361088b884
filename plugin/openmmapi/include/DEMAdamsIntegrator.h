#ifndef VIBRO_OPENMM_DEM_ADAMS_INTEGRATOR_H_
#define VIBRO_OPENMM_DEM_ADAMS_INTEGRATOR_H_

/*
 * DEMAdamsIntegrator: the native ABM4 (PECE / PEC) integrator of vibro-openmm, the compiled
 * equivalent of the CustomIntegrator of vibro_openmm/engine/integrators.py (docs/native.md).
 */

#include "openmm/Integrator.h"
#include "openmm/Kernel.h"
#include "internal/windowsExportVibro.h"
#include <string>
#include <vector>

namespace VibroOpenMM {

/**
 * Fourth-order Adams-Bashforth-Moulton integrator of a 2-D DEM system, with the explicit midpoint
 * start-up (NumStartupSteps steps), in the DOF convention of vibro-openmm:
 *
 * - media: x and y translate, the z velocity is the angular velocity omega (rad/ms), the z force is
 *   the torque and the z "mass" the moment of inertia; the z position never moves and the rotation
 *   angle accumulates in the integrator (getAngles);
 * - boundary pseudo-particles are kinematic: position c + Rot(theta(t) - theta(0)) (X - c) + d(t) - d(0)
 *   and its time derivative, from the harmonic motion law of their body (addBody,
 *   addTranslationHarmonic, addRotationHarmonic); their z velocity is theta'(t); every harmonic of
 *   a body with a ramp R > 0 (setBodyRamp) has its amplitude scaled by s(t) = 10 tau^3 - 15 tau^4
 *   + 6 tau^5, tau = min(max(t / R, 0), 1), and its rate by the product rule (s' a sin + s a w cos);
 * - the acceleration of a media DOF is (f + m (g - c v)) / m with gravity g (x, y) and drag c.
 *
 * The time is t = t0 + n dt. Where a sample-time parameter is set (the DEMContactForce's), it is set
 * to the time of the one evaluation per step whose state enters the Adams history; the angle
 * parameter of every rotating body is set at every stage time. Units: mm, ms, g; m/s; rad, rad/ms.
 */
class OPENMM_EXPORT_VIBRO DEMAdamsIntegrator : public OpenMM::Integrator {
public:
    /** The Adams schemes: PECE evaluates the corrected state, PEC keeps the predicted evaluation. */
    enum Scheme {
        PECE = 0,
        PEC = 1
    };
    /** Explicit midpoint steps before the Adams scheme takes over. */
    static const int NumStartupSteps = 3;
    /**
     * @param stepSize   the time step dt (ms)
     * @param scheme     PECE or PEC
     * @param startTime  t0 (ms)
     */
    DEMAdamsIntegrator(double stepSize, Scheme scheme = PECE, double startTime = 0.0);
    Scheme getScheme() const {
        return scheme;
    }
    double getStartTime() const {
        return startTime;
    }
    /** Gravity acting on the media, (gx, gy) in mm/ms^2. */
    void setGravity(double gx, double gy);
    void getGravity(double& gx, double& gy) const;
    /** Whether the media rotation DOFs are integrated (the angle accumulates); default true. */
    void setRotation(bool rotation);
    bool getRotation() const {
        return rotation;
    }
    /**
     * Add a body with its motion centre c (mm); bodies are numbered from 0 in order of addition.
     * @return the body index
     */
    int addBody(double cx, double cy);
    int getNumBodies() const {
        return (int) bodies.size();
    }
    /**
     * Add a translation harmonic d(t) = (ax sin(w t + px), ay sin(w t + py)) to a body.
     *
     * @param body    body index
     * @param ax, ay  amplitudes (mm)
     * @param omega   angular frequency w (rad/ms)
     * @param px, py  phases (rad)
     * @param dx0, dy0  its displacement at t = 0 (mm), subtracted so that the body starts at rest frame
     */
    void addTranslationHarmonic(int body, double ax, double ay, double omega, double px, double py,
                                double dx0, double dy0);
    /**
     * Add a rotation harmonic theta(t) = a sin(w t + p) about the body's centre.
     *
     * @param theta0  its angle at t = 0 (rad), subtracted
     */
    void addRotationHarmonic(int body, double amplitude, double omega, double phase, double theta0);
    /**
     * Set the ramp of a body's motion law (default 0: full amplitude from t = 0): every harmonic's
     * amplitude is scaled by s(t) = 10 tau^3 - 15 tau^4 + 6 tau^5, tau = min(max(t / ramp, 0), 1)
     * (t the absolute time, not t - t0), velocity and acceleration continuous. The offsets dx0, dy0
     * and theta0 of its harmonics are the ramped values at t = 0 (0 for ramp > 0).
     *
     * @param ramp  the ramp duration R (ms), finite and >= 0
     */
    void setBodyRamp(int body, double ramp);
    double getBodyRamp(int body) const;
    /** Name of the context parameter to set to the rotation angle of a body (rad); "" for none. */
    void setBodyAngleParameter(int body, const std::string& name);
    std::string getBodyAngleParameter(int body) const;
    /** Name of the context parameter set to the event sample time (ms); "" (default) for none. */
    void setSampleTimeParameter(const std::string& name);
    const std::string& getSampleTimeParameter() const {
        return sampleParameter;
    }
    /**
     * Add a particle (in System order).
     *
     * @param boundary     true for a kinematic boundary pseudo-particle
     * @param body         its body (boundary particles; ignored for media)
     * @param rx, ry       body-frame position relative to the body centre, X - c (mm; boundary)
     * @param mass         mass (g)
     * @param inertia      moment of inertia (g mm^2; media)
     * @param dragLinear   linear drag coefficient (1/ms; media)
     * @param dragAngular  angular drag coefficient (1/ms; media)
     * @return the particle index
     */
    int addParticle(bool boundary, int body, double rx, double ry, double mass, double inertia,
                    double dragLinear, double dragAngular);
    int getNumParticles() const {
        return (int) particles.size();
    }
    void getParticleParameters(int index, bool& boundary, int& body, double& rx, double& ry,
                               double& mass, double& inertia, double& dragLinear, double& dragAngular) const;
    /** Steps taken since the start. */
    long long getStepCount() const;
    /** Time of the current state (ms): t0 + n dt after every step. */
    double getTime() const;
    /**
     * The state variables under the CustomIntegrator's names: "t" (ms) and "nstep". Setting them
     * changes the next step only as it would the CustomIntegrator's (the time after a step is
     * t0 + n dt again; nstep < NumStartupSteps means start-up steps).
     */
    double getGlobalVariableByName(const std::string& name) const;
    void setGlobalVariableByName(const std::string& name, double value);
    /**
     * Per-DOF state under the CustomIntegrator's names, 3 values per particle (x, y, z) in System
     * order: "phi" (the accumulated rotation angle on z, rad), the Adams history "a0".."a3"
     * (accelerations, mm/ms^2 and rad/ms^2) and "u0".."u3" (rates, m/s and rad/ms), newest first.
     */
    std::vector<double> getPerDofValues(const std::string& name) const;
    void setPerDofValues(const std::string& name, const std::vector<double>& values);
    /** Advance by a number of steps. */
    void step(int steps);

    /** One translation harmonic of a body (see addTranslationHarmonic). */
    struct TranslationHarmonic {
        double ax, ay, omega, px, py, dx0, dy0;
    };
    /** One rotation harmonic of a body (see addRotationHarmonic). */
    struct RotationHarmonic {
        double amplitude, omega, phase, theta0;
    };
    /** A body: centre, ramp (ms), harmonics and angle parameter name. */
    struct Body {
        double cx, cy, ramp;
        std::vector<TranslationHarmonic> translation;
        std::vector<RotationHarmonic> rotation;
        std::string angleParameter;
    };
    /** A particle (see addParticle). */
    struct Particle {
        bool boundary;
        int body;
        double rx, ry, mass, inertia, dragLinear, dragAngular;
    };
    const Body& getBody(int body) const;
protected:
    void initialize(OpenMM::ContextImpl& context);
    void cleanup();
    std::vector<std::string> getKernelNames();
    double computeKineticEnergy();
    bool kineticEnergyRequiresForce() const {
        return false;
    }
    void createCheckpoint(std::ostream& stream) const;
    void loadCheckpoint(std::istream& stream);
private:
    Scheme scheme;
    double startTime, gravityX, gravityY;
    bool rotation;
    std::string sampleParameter;
    std::vector<Body> bodies;
    std::vector<Particle> particles;
    mutable OpenMM::Kernel kernel;
};

} // namespace VibroOpenMM

#endif // VIBRO_OPENMM_DEM_ADAMS_INTEGRATOR_H_
