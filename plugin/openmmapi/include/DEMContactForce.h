#ifndef VIBRO_OPENMM_DEM_CONTACT_FORCE_H_
#define VIBRO_OPENMM_DEM_CONTACT_FORCE_H_

/*
 * DEMContactForce: the DEM contact force of vibro-openmm (docs/model.md sections 2, 2a, 3, 4, 5, 7).
 *
 * Units are the project's: mm, ms, g, so force N, energy mJ, stress MPa, stiffness N/mm,
 * velocity mm/ms = m/s. OpenMM's labels (nm, ps, amu, kJ/mol) are only labels.
 *
 * Degrees of freedom (docs/design.md section 3): every particle moves in the x-y plane; its z velocity is
 * its angular velocity omega about z and its z force is the torque about z. The force reads the
 * positions and velocities of the context and writes the in-plane contact forces and the z torques.
 */

#include "openmm/Context.h"
#include "openmm/Force.h"
#include "internal/windowsExportVibro.h"
#include <string>
#include <vector>

namespace VibroOpenMM {

/**
 * DEM contact force between spheres moving in a plane: medium particles (balls) and boundary
 * pseudo-particles (one per contour segment of a body, docs/model.md section 2a).
 *
 * Per particle: radius (mm), type (material index, 0..numTypes-1), role (Medium or Boundary), and for
 * boundary pseudo-particles the body id, the global segment id, the body-frame unit normal (nx, ny)
 * of the contour, pointing into the free space, and its arc (setBoundaryArc: the curvature kappa,
 * 1/mm, > 0 where the contour bends toward the free side, and the two joint lines that bound it;
 * docs/model.md 2a).
 * A boundary particle's position is the contour point P_j, its velocity the body's velocity there and
 * its z velocity the body's angular velocity; its normal is n_j = Rot(theta_body) (nx, ny), with
 * theta_body 0 unless setBodyRotates(body, true), in which case it is read from the global context
 * parameter bodyAngleParameter(body) (rad). A boundary particle's radius is the reach of its arc:
 * every ball touching it has its centre within R + radius of P_j.
 *
 * Masses come from the System; boundary particles (and particles of mass 0) have infinite mass in the
 * formulas. Medium-medium pairs are the pairs with d < R_i + R_j; a medium touches a boundary arc
 * that owns it with 0 < gap < R_i (demArcContact in internal/DEMContactLaws.h). Only pairs whose
 * stored positions are closer than the cutoff distance are examined: the cutoff must exceed 2 R_max
 * for media and R_max plus the largest boundary radius (vibro_openmm.plugin.default_cutoff computes
 * it; docs/plugin.md). Boundary-boundary pairs never interact.
 *
 * Normal law (force on i along +n, F_n = max(0, elastic + damping)), tangential law and rolling law
 * as in docs/model.md sections 3-5. Per type pair: eStar (MPa), damping (A in ms for
 * HertzKuwabaraKono, alpha for HertzTsuji, zeta for Linear, unused for Hertz), kn (N/mm, Linear
 * only), mu, gammaT (1/ms), muR.
 *
 * Fused mode (includeElastic true, the default): the force computes every term. Otherwise a
 * CustomNonbondedForce is expected to supply the elastic normal term of medium-medium pairs
 * (Hertz: energy 2/5 k1 delta^(5/2); Linear: 1/2 kn delta^2), and this force adds F_n - elastic
 * along n (F_n clamped as a whole), plus all tangential and rolling terms. Boundary pairs are always
 * computed entirely by this force.
 *
 * Energy: the elastic energy of boundary contacts, and of medium-medium contacts in fused mode
 * (Hertz family 2/5 k1 delta^(5/2), Linear 1/2 kn delta^2).
 *
 * Contact events (docs/model.md section 7; one per contact of a medium with a body surface): a
 * sample is taken in a force evaluation where the global parameter sampleTimeParameter() (ms;
 * default -1) differs from its value at the previous sample; accumulations use dt = this sample
 * time - previous sample time. Finished events are buffered in the context and drained with
 * getEvents().
 */
class OPENMM_EXPORT_VIBRO DEMContactForce : public OpenMM::Force {
public:
    /** Normal contact law (docs/model.md section 3). */
    enum NormalLaw {
        Hertz = 0,
        HertzKuwabaraKono = 1,
        HertzTsuji = 2,
        Linear = 3
    };
    /** Tangential contact law (docs/model.md section 4). */
    enum TangentialLaw {
        TangentialNone = 0,
        Coulomb = 1
    };
    /** Rolling resistance law (docs/model.md section 5). */
    enum RollingLaw {
        RollingNone = 0,
        RollingConstant = 1
    };
    /** Role of a particle. */
    enum ParticleRole {
        Medium = 0,
        Boundary = 1
    };
    /** Number of doubles per event returned by getEvents() (the fields of EVENT_DTYPE). */
    static const int NumEventFields = 11;
    /** Number of doubles per open contact in getContactState() after the header. */
    static const int NumContactStateFields = 10;
    /** Number of doubles of the header of getContactState(). */
    static const int NumContactStateHeader = 2;
    /** Most elements of getStepMaxOverlapFractions() (steps between two calls). */
    static const int MaxOverlapRecordSteps = 1 << 20;
    /**
     * Create a DEMContactForce.
     *
     * @param numTypes   the number of particle types (materials); every type pair starts with all
     *                   parameters 0
     */
    explicit DEMContactForce(int numTypes = 1);
    /** Get the number of particle types. */
    int getNumTypes() const {
        return numTypes;
    }
    /** Get the number of particles (must equal the System's). */
    int getNumParticles() const {
        return (int) particles.size();
    }
    /**
     * Add a particle. Call once for every particle of the System, in order.
     *
     * @param radius    radius, mm (> 0); Boundary: the reach of the arc
     * @param type      type (material) index, 0..numTypes-1
     * @param role      Medium or Boundary
     * @param body      body id (Boundary; -1 for media)
     * @param segment   global segment id (Boundary; -1 for media)
     * @param nx        x component of the body-frame unit normal (Boundary)
     * @param ny        y component of the body-frame unit normal (Boundary)
     * @return the index of the particle
     */
    int addParticle(double radius, int type, int role = Medium, int body = -1, int segment = -1,
                    double nx = 0.0, double ny = 0.0);
    /** Get the parameters of a particle (see addParticle). */
    void getParticleParameters(int index, double& radius, int& type, int& role, int& body,
                               int& segment, double& nx, double& ny) const;
    /** Set the parameters of a particle (see addParticle). */
    void setParticleParameters(int index, double radius, int type, int role, int body, int segment,
                               double nx, double ny);
    /**
     * Set the arc of a boundary particle (docs/model.md 2a). In the particle's frame, a point is
     * (t, h) = ((x - P) . tau, (x - P) . n) with tau = (-n_y, n_x); the arc owns the points with
     * (t - startT) startC + (h - startH) startS >= 0 and (t - endT) endC + (h - endH) endS < 0.
     *
     * @param index     the particle (role Boundary)
     * @param curvature curvature kappa, 1/mm (> 0 where the contour bends toward the free side)
     * @param startT    t of the start joint point, mm
     * @param startH    h of the start joint point, mm
     * @param startC    tau component of the unit tangent at the start joint
     * @param startS    n component of the unit tangent at the start joint
     * @param endT      t of the end joint point, mm
     * @param endH      h of the end joint point, mm
     * @param endC      tau component of the unit tangent at the end joint
     * @param endS      n component of the unit tangent at the end joint
     */
    void setBoundaryArc(int index, double curvature, double startT, double startH, double startC,
                        double startS, double endT, double endH, double endC, double endS);
    /** Get the arc of a boundary particle (see setBoundaryArc). */
    void getBoundaryArc(int index, double& curvature, double& startT, double& startH, double& startC,
                        double& startS, double& endT, double& endH, double& endC, double& endS) const;
    /**
     * Set the parameters of a type pair (symmetric: sets (type1, type2) and (type2, type1)).
     *
     * @param eStar    effective Young's modulus E*, MPa
     * @param damping  A (ms) for HertzKuwabaraKono, alpha for HertzTsuji, zeta for Linear
     * @param kn       normal stiffness, N/mm (Linear only)
     * @param mu       Coulomb friction coefficient
     * @param gammaT   tangential viscous rate, 1/ms
     * @param muR      rolling friction coefficient
     */
    void setPairParameters(int type1, int type2, double eStar, double damping, double kn, double mu,
                           double gammaT, double muR);
    /** Get the parameters of a type pair (see setPairParameters). */
    void getPairParameters(int type1, int type2, double& eStar, double& damping, double& kn,
                           double& mu, double& gammaT, double& muR) const;
    /** Get the normal law. */
    int getNormalLaw() const {
        return normalLaw;
    }
    /** Set the normal law (a NormalLaw value). */
    void setNormalLaw(int law);
    /** Get the tangential law. */
    int getTangentialLaw() const {
        return tangentialLaw;
    }
    /** Set the tangential law (a TangentialLaw value). */
    void setTangentialLaw(int law);
    /** Get the rolling law. */
    int getRollingLaw() const {
        return rollingLaw;
    }
    /** Set the rolling law (a RollingLaw value). */
    void setRollingLaw(int law);
    /** Whether the elastic normal term of medium-medium pairs is computed here (fused mode). */
    bool getIncludeElastic() const {
        return includeElastic;
    }
    /** Set whether the elastic normal term of medium-medium pairs is computed here. */
    void setIncludeElastic(bool include) {
        includeElastic = include;
    }
    /** Get the cutoff distance between stored positions, mm. */
    double getCutoffDistance() const {
        return cutoff;
    }
    /** Set the cutoff distance between stored positions, mm (> 0). */
    void setCutoffDistance(double distance);
    /**
     * Set whether a body rotates: its boundary normals are then rotated by the global parameter
     * bodyAngleParameter(body) (rad, default 0), which the integrator sets.
     */
    void setBodyRotates(int body, bool rotates);
    /** Get whether a body rotates. */
    bool getBodyRotates(int body) const;
    /** Get the ids of the rotating bodies, ascending. */
    std::vector<int> getRotatingBodies() const {
        return rotatingBodies;
    }
    /** Name of the global parameter holding the rotation angle of a body (rad). */
    static std::string bodyAngleParameter(int body) {
        return "vibro_body" + std::to_string(body) + "_angle";
    }
    /** Name of the global parameter holding the time of the current event sample (ms). */
    static std::string sampleTimeParameter() {
        return "vibro_sample_time";
    }
    /**
     * Copy the per-particle data, laws, type-pair parameters and cutoff to a live context. The number
     * of particles, the fused mode and the set of rotating bodies cannot change this way.
     */
    void updateParametersInContext(OpenMM::Context& context);
    /**
     * Return and clear the finished contact events of a context: a flat vector of NumEventFields
     * doubles per event, fields in the order of EVENT_DTYPE (docs/interfaces.md): segment, body,
     * particle, t_start (ms), duration (ms), v_n (m/s), v_t (m/s), f_max (N), delta_max (mm),
     * w_n (mJ), w_t (mJ). Particle indices are System indices. An event is one contact of a
     * medium with a body surface, however many of the body's pseudo-particles it touched; segment
     * is that of the pseudo-particle of first touch, f_max the largest magnitude of the summed
     * normal force vector (docs/model.md section 7).
     */
    std::vector<double> getEvents(OpenMM::Context& context);
    /**
     * Get the open-contact state of a context (to checkpoint it): NumContactStateHeader doubles
     * (time of the last sample in ms, 1 if a sample was taken else 0), then NumContactStateFields
     * doubles per open contact: particle, boundary particle of first touch (System indices; the
     * contact is that of the particle with the boundary particle's body), t_start (ms),
     * v_n (m/s), v_t (m/s), f_max (N), delta_max (mm), w_n (mJ), w_t (mJ), n_steps.
     */
    std::vector<double> getContactState(OpenMM::Context& context);
    /** Replace the open-contact state of a context by one from getContactState(). */
    void setContactState(OpenMM::Context& context, const std::vector<double>& state);
    /**
     * Return and clear the overlap record of a context: the largest overlap of each step since the
     * previous call, for a run's overlap guard, which reads it once per block and so sees every
     * evaluation of every step without a download per step.
     *
     * Element k is the largest overlap delta = R_i + R_j - d (a boundary contact's d measured from
     * its sphere centre c_j) over the smaller radius of its pair, a dimensionless fraction (media
     * pairs and boundary contacts alike; 0 where no pair touched), among the contacts of every
     * evaluation that computed forces while the context's step count (Context::getStepCount) was
     * c + k, c being the step count at the previous call (0 before the first call). An integrator
     * that advances the step count after each step's evaluations, as DEMAdamsIntegrator and
     * OpenMM's CustomIntegrator do, so puts every evaluation of its (k + 1)-th step after the call
     * into element k: the start-up stages, predictor and corrector alike. Evaluations at a step
     * count below c (a checkpoint of an earlier state loaded since) go to element 0, those from
     * c + MaxOverlapRecordSteps - 1 on to the last element; evaluations of the energy alone
     * (getState with energy and without forces) are not recorded. The vector ends at the last step
     * evaluated (empty when nothing was). On CUDA and OpenCL the record is kept in single precision
     * on the device and downloaded only here.
     */
    std::vector<double> getStepMaxOverlapFractions(OpenMM::Context& context);
    /** Always false: DEM sections are not periodic. */
    bool usesPeriodicBoundaryConditions() const {
        return false;
    }
protected:
    OpenMM::ForceImpl* createImpl() const;
private:
    struct ParticleInfo {
        double radius, nx, ny;
        int type, role, body, segment;
        double arc[9]; // curvature, start (t, h, c, s), end (t, h, c, s); NaN until set
    };
    struct PairInfo {
        double eStar, damping, kn, mu, gammaT, muR;
    };
    void checkType(int type, const char* name) const;
    int numTypes;
    int normalLaw, tangentialLaw, rollingLaw;
    bool includeElastic;
    double cutoff;
    std::vector<ParticleInfo> particles;
    std::vector<PairInfo> pairs;
    std::vector<int> rotatingBodies;
};

} // namespace VibroOpenMM

#endif // VIBRO_OPENMM_DEM_CONTACT_FORCE_H_
